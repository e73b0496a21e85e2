"""Or-node labeling in a real browser: walk a task's parse by keyboard and click, watch the
plan grow, save, land on the next scene without an annotation for the task."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect
from ui_helpers import add_scene, oracle_label, screenshot

pytestmark = pytest.mark.browser

TASK = "make_tea"


def plan_on_page(page) -> list[str]:  # type: ignore[no-untyped-def]
    return page.locator("#plan-list li:not(.pending-step) code").all_inner_texts()


def test_label_the_or_nodes_of_a_task_and_see_the_plan_update(page, server) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, task=TASK, seed=21)
    other_id = add_scene(server.settings, task=TASK, seed=22)
    label, aog = oracle_label(server.settings, scene_id, TASK)
    assert label.feasible and len(label.choices) >= 5

    page.goto(f"/scenes/{scene_id}/tasks/{TASK}")
    expect(page.locator("#decision-title")).to_have_text("Task")
    assert page.locator("#aog .aog-or").count() == sum(1 for n in aog.nodes if n.type == "or")
    assert plan_on_page(page) == []
    assert page.locator("#save").is_disabled()

    for k, branch in enumerate(label.choices):
        current = aog.walk(label.choices[:k]).next_or_node
        expect(page.locator("#decision-title")).to_have_text(aog.or_node_label(current))
        # The or-nodes decided so far carry their depth-first number in the graph.
        assert page.locator("#aog .or-order-text").count() == k + 1
        if k == 2:
            # By click on the branch button, once; the rest by keys 1/2 and Enter.
            page.locator(f'#decision-branches [data-branch="{branch}"]').click()
        else:
            page.keyboard.press(str(branch + 1))
            expect(page.locator(f'#decision-branches [data-branch="{branch}"]')).to_have_attribute(
                "aria-checked", "true"
            )
            page.keyboard.press("Enter")
        expected = [str(a) for a in aog.walk(label.choices[: k + 1]).plan]
        assert plan_on_page(page) == expected, f"after or-node {k + 1}"
        if k == 3:
            # Unchosen branches fade: every pruned node is drawn with the `pruned` class.
            assert page.locator("#aog .aog-node.pruned").count() > 0
            screenshot(page, "label-or-nodes-midway")

    expect(page.locator("#decision-title")).to_have_text("Parse complete")
    assert plan_on_page(page) == [str(a) for a in label.plan]
    assert page.locator("#save").is_enabled()
    screenshot(page, "label-or-nodes-complete")

    page.keyboard.press("Enter")  # saves, then goes on to the next scene lacking this task
    page.wait_for_url(re.compile(rf"/scenes/(?!{scene_id}/)\d+/tasks/{TASK}$"))
    saved = page.request.get(f"/api/annotations?scene_id={scene_id}&task={TASK}").json()
    assert saved["count"] == 1
    assert saved["data"][0]["choices"] == list(label.choices)
    assert saved["data"][0]["plan"] == [str(a) for a in label.plan]
    assert saved["data"][0]["annotator"] == "ui-admin"
    assert other_id  # a scene without an annotation existed to go on to


def test_backspace_steps_back_and_an_earlier_choice_can_change(page, server) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, task=TASK, seed=23)
    page.goto(f"/scenes/{scene_id}/tasks/{TASK}")
    page.keyboard.press("2")  # the root's second branch: task_fail
    page.keyboard.press("Enter")
    assert plan_on_page(page) == ["task_fail(task_fail)"]
    expect(page.locator("#decision-title")).to_have_text("Parse complete")
    page.keyboard.press("Backspace")
    expect(page.locator("#decision-title")).to_have_text("Task")
    # The choice made before is pre-selected again, and can be changed.
    expect(page.locator('#decision-branches [data-branch="1"]')).to_have_attribute(
        "aria-checked", "true"
    )
    page.keyboard.press("1")
    page.keyboard.press("Enter")
    assert plan_on_page(page) == []
    expect(page.locator("#decision-title")).to_have_text("Reach(cup)")
