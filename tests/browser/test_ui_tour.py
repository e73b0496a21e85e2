"""Every page in a real browser: it loads without script errors (CSP on) and shows its
content; "Try it" plans with the active model and steps through the plan on the image."""

from __future__ import annotations

import pytest
from api_helpers import register_model
from playwright.sync_api import expect
from ui_helpers import add_generated_samples, add_scene, screenshot

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def models(server) -> None:  # type: ignore[no-untyped-def]
    register_model(server.settings, "action_lstm")
    register_model(server.settings, "aog_lstm")


def test_every_page_loads_without_script_errors(page, server, models) -> None:  # type: ignore[no-untyped-def]
    pool = [add_scene(server.settings, task="make_tea", seed=s, split="pool") for s in (41, 42)]
    add_generated_samples(server.settings, pool, "make_tea")
    for path, name, check in [
        ("/", "dashboard", "#task-table tbody tr"),
        ("/scenes", "scenes", "#scene-grid .scene-card"),
        ("/tasks", "tasks", ".task-card .aog-mini svg"),
        ("/tasks/make_tea", "task", "#aog .aog-or"),
        ("/models", "models", "[data-kind] table"),
        ("/jobs", "jobs-idle", "#job-list li"),
        ("/review", "review", "#queue .queue-item"),
    ]:
        page.goto(path)
        expect(page.locator(check).first).to_be_visible()
        screenshot(page, f"tour-{name}")


def test_try_it_plans_with_the_active_model_step_by_step(page, server, models) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, task="pour_water", seed=51)
    page.goto(f"/plan?scene={scene_id}&task=pour_water")
    expect(page.locator("#plan-task")).to_have_value("pour_water")
    page.locator("#plan-go").click()
    steps = page.locator("#plan-list li")
    expect(steps.first).to_be_visible()
    n = steps.count()
    assert n >= 1
    expect(page.locator("#plan-meta")).to_contain_text("action_lstm v")
    # Played step by step: at the end every step is shown; Prev hides the last one again.
    expect(page.locator("#step-pos")).to_have_text(f"step {n} of {n}", timeout=15_000)
    if n > 1:
        page.locator("#step-prev").click()
        expect(page.locator("#step-pos")).to_have_text(f"step {n - 1} of {n}")
        assert page.locator("#plan-list li.shown").count() == n - 1
    screenshot(page, "try-it")

    # A pasted scene with an unknown class: the service's message names the allowed ones.
    page.get_by_label("Paste scene JSON").check()
    page.fill("#scene-json", '{"objects": [{"class": "mug", "bbox": [0.1, 0.1, 0.2, 0.2]}]}')
    page.locator("#plan-go").click()
    error = page.locator("#plan-error")
    expect(error).to_be_visible()
    expect(error).to_contain_text("mug")
    expect(error).to_contain_text("cup")
    expect(page.locator("#plan-list li")).to_have_count(0)  # the old plan is gone
    expect(page.locator("#plan-meta")).to_have_text("")
    page.fill("#scene-json", "{not json")
    page.locator("#plan-go").click()
    expect(error).to_contain_text("not valid JSON")
    screenshot(page, "try-it-error")


def test_models_page_rolls_back_to_an_older_version(page, server, models) -> None:  # type: ignore[no-untyped-def]
    newest = register_model(server.settings, "action_lstm")  # becomes the active one
    page.goto("/models")
    section = page.locator('[data-kind="action_lstm"]')
    active = section.locator("tr.active-row th")
    expect(active).to_contain_text(f"v{newest}")
    older = newest - 1
    section.get_by_role("button", name=f"Roll back to v{older}").click()
    expect(section.locator("tr.active-row th")).to_contain_text(f"v{older}")
    expect(section.get_by_role("button", name=f"Activate v{newest}")).to_be_visible()
    screenshot(page, "models-rolled-back")
