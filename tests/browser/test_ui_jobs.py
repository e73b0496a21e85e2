"""Jobs in a real browser: start a (tiny) training job, watch its progress bar move and the
job finish, with its loss curve drawn and its log shown."""

from __future__ import annotations

import json
import time

import pytest
from playwright.sync_api import expect
from ui_helpers import screenshot

pytestmark = pytest.mark.browser

# A small AOG-LSTM on the seeded annotations; the server paces epochs (job_min_epoch_seconds)
# so that it lasts long enough to be watched.
TINY = {
    "config": {"epochs": 100, "hidden": 16, "feature_hidden": 16, "val_every": 5, "ensemble": 1}
}


def test_start_a_job_and_see_its_progress_bar_move_and_finish(page, server) -> None:  # type: ignore[no-untyped-def]
    page.goto("/jobs")
    page.select_option("#job-kind", "train_aog_lstm")
    page.fill("#job-params", json.dumps(TINY))
    page.locator("#start-one").click()
    expect(page.locator("#detail-h")).to_contain_text("train aog lstm")
    bar = page.locator("#job-progress-bar")
    widths: list[float] = []

    def read_width() -> None:
        style = bar.get_attribute("style") or ""
        width = float(style.split("width:")[1].split("%")[0]) if "width:" in style else 0.0
        if not widths or widths[-1] != width:
            widths.append(width)

    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        read_width()
        if 0 < widths[-1] < 100 and len(widths) == 2:
            screenshot(page, "jobs-running")
        if bar.get_attribute("data-state") in ("succeeded", "failed", "cancelled"):
            break
        time.sleep(0.2)
    # The state can turn between reading the width and reading the state: read it once more.
    read_width()
    assert bar.get_attribute("data-state") == "succeeded", page.locator("#job-result").inner_text()
    assert widths[-1] == 100.0
    # It moved: at least one value strictly between empty and full was shown on the way.
    assert any(0 < w < 100 for w in widths), widths
    assert widths == sorted(widths)
    expect(page.locator("#job-state .badge")).to_have_text("succeeded")
    assert page.locator("#chart-loss path.chart-line").count() >= 1
    expect(page.locator("#job-log")).to_contain_text("AOG-LSTM")
    expect(page.locator("#job-result")).to_contain_text("Finished")
    assert page.locator("#job-cancel").is_hidden()
    screenshot(page, "jobs-finished")


def test_cancel_a_running_job(page, server) -> None:  # type: ignore[no-untyped-def]
    long_run = {"config": {**TINY["config"], "epochs": 5000}}
    page.goto("/jobs")
    page.select_option("#job-kind", "train_aog_lstm")
    page.fill("#job-params", json.dumps(long_run))
    page.locator("#start-one").click()
    expect(page.locator("#job-state .badge")).to_have_text("running", timeout=20_000)
    page.locator("#job-cancel").click()
    expect(page.locator("#job-state .badge")).to_have_text("cancelled", timeout=30_000)
    expect(page.locator("#job-progress-bar")).to_have_attribute("data-state", "cancelled")
    assert page.locator("#job-cancel").is_hidden()
    screenshot(page, "jobs-cancelled")
