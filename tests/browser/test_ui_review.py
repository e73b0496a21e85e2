"""Review in a real browser: accept, correct (through the or-node labeler) and reject one
generated sample each, most uncertain first, and watch the counts change."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from ui_helpers import add_generated_samples, add_scene, screenshot

pytestmark = pytest.mark.browser

TASK = "pour_water_pot"


def counts(page) -> dict[str, int]:  # type: ignore[no-untyped-def]
    out = {}
    for state in ("pending", "accepted", "corrected", "rejected"):
        out[state] = int(page.locator(f'[data-count="{state}"] dd').inner_text())
    return out


def test_review_one_sample_of_each_action_and_see_the_counts_change(page, server) -> None:  # type: ignore[no-untyped-def]
    scenes = [add_scene(server.settings, task=TASK, seed=s, split="pool") for s in (31, 32, 33)]
    add_generated_samples(server.settings, scenes, TASK)

    page.goto(f"/review?task={TASK}")
    queue = page.locator("#queue .queue-item")
    expect(queue).to_have_count(3)
    # Most uncertain first.
    shown = [float(t) for t in page.locator("#queue .unc-text").all_inner_texts()]
    assert shown == sorted(shown, reverse=True)
    assert page.locator("#parse .parse-item").count() >= 3
    assert page.locator("#parse .dist-bar").count() >= 6
    assert page.locator("#review-plan li").count() >= 3
    expect(page.locator("#queue-left")).to_have_text("3 left")
    before = counts(page)
    screenshot(page, "review-first")

    page.keyboard.press("a")
    expect(page.locator("#queue .queue-item")).to_have_count(2)
    expect(page.locator("#queue-left")).to_have_text("2 left")
    after_accept = counts(page)
    assert after_accept["accepted"] == before["accepted"] + 1
    assert after_accept["pending"] == before["pending"] - 1

    page.keyboard.press("r")
    expect(page.locator("#queue .queue-item")).to_have_count(1)
    assert counts(page)["rejected"] == before["rejected"] + 1

    # Correct: the or-node labeler opens with the sample's parse; change one decision.
    last = page.locator("#queue .queue-item").first.get_attribute("data-sample")
    page.keyboard.press("c")
    page.wait_for_url(re.compile(rf"/scenes/\d+/tasks/{TASK}\?sample={last}$"))
    scene_id = int(re.search(r"/scenes/(\d+)/", page.url).group(1))
    expect(page.locator("#decision-title")).to_have_text("Parse complete")
    original = page.locator("#plan-list code").all_inner_texts()
    # Flip the EmptyCup decision by clicking its other branch number in the graph.
    empty_cup = page.locator("#aog .aog-or").filter(
        has=page.locator("text.or-label", has_text="EmptyCup")
    )
    node = empty_cup.get_attribute("data-node")
    chosen = page.locator(f'#aog .aog-edge.chosen[data-or-node="{node}"]').get_attribute(
        "data-branch"
    )
    other = 1 - int(chosen)
    page.locator(f'#aog .branch-key[data-or-node="{node}"][data-branch="{other}"]').click()
    corrected = page.locator("#plan-list code").all_inner_texts()
    assert corrected != original
    assert ("pour_away(water)" in corrected) != ("pour_away(water)" in original)
    expect(page.locator("#save")).to_be_enabled()
    screenshot(page, "review-correcting")
    page.locator("#save").click()
    page.wait_for_url(re.compile(r"/review"))
    expect(page.locator("#queue .queue-item")).to_have_count(0)
    final = counts(page)
    assert final["corrected"] == before["corrected"] + 1
    assert final["pending"] == before["pending"] - 3
    expect(page.locator("#sample-title")).to_have_text("All done here")
    # The correction became an annotation with the corrected plan.
    saved = page.request.get(f"/api/annotations?scene_id={scene_id}&task={TASK}").json()
    assert saved["count"] == 1
    assert saved["data"][0]["plan"] == corrected
    assert saved["data"][0]["source"] == "review"
    screenshot(page, "review-done")


def test_an_annotator_may_not_review_and_is_told_why(new_context, server) -> None:  # type: ignore[no-untyped-def]
    scene = add_scene(server.settings, task="pour_water", seed=34, split="pool")
    add_generated_samples(server.settings, [scene], "pour_water")
    page = new_context("ui-annotator-only", "annotator").new_page()
    page.goto("/review?task=pour_water")
    expect(page.locator("#queue .queue-item")).to_have_count(1)
    before = counts(page)
    page.keyboard.press("a")
    expect(page.locator(".toast-error")).to_contain_text("Not allowed")
    expect(page.locator(".toast-error")).to_contain_text("review")
    assert counts(page) == before
    expect(page.locator("#queue .queue-item")).to_have_count(1)


def test_the_queue_says_why_each_sample_is_in_it(page, server) -> None:  # type: ignore[no-untyped-def]
    """After the score_samples job, the queue comes in priority order and the sample shown
    lists its reasons; the paper's order is one select away."""
    from api_helpers import wait_until

    from app.db import get_database
    from app.jobs import queue as jobs

    task = "make_tea"
    scenes = [add_scene(server.settings, task=task, seed=s, split="pool") for s in (41, 42)]
    add_generated_samples(server.settings, scenes, task)
    database = get_database(server.settings)
    with database.transaction() as session:
        job_id = jobs.enqueue(session, "score_samples", {"committee": 0}, allow_parallel=True).id

    def finished() -> bool:
        with database.transaction(readonly=True) as session:
            return jobs.get_job(session, job_id).state == "succeeded"

    wait_until(finished, timeout=60)
    page.goto(f"/review?task={task}")
    expect(page.locator("#queue .queue-item")).to_have_count(2)
    reasons = page.locator("#sample-reasons li")
    expect(reasons.last).to_contain_text("uncertainty")
    # Any other reason is a coverage one: no Action-LSTM or committee took part here.
    for text in reasons.all_inner_texts()[:-1]:
        assert text.startswith(("no annotation of ", "the plan uses the ")), text
    page.select_option("#r-rank", "uncertainty")
    page.locator("#review-filters button[type=submit]").click()
    page.wait_for_url(re.compile(r"rank=uncertainty"))
    shown = [float(t) for t in page.locator("#queue .unc-text").all_inner_texts()]
    assert shown == sorted(shown, reverse=True)
