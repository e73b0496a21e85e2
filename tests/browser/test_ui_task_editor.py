"""The AOG editor in a real browser: a new task is written in the notation, its errors shown
at their line as it is typed, its graph drawn with the parse count; saved, it is a task of
the service; editing it says what happens to its annotations."""

from __future__ import annotations

import re

import pytest
from playwright.sync_api import expect

pytestmark = pytest.mark.browser

GRAPH = "Task(A[ GetCup, Reach(bowl), pour_into(bowl), place_back(cup) ])"


def test_write_check_draw_and_save_a_new_task(page, server) -> None:  # type: ignore[no-untyped-def]
    page.goto("/tasks")
    page.get_by_role("link", name="New task").click()
    expect(page).to_have_url(f"{server.url}/tasks/new")
    page.fill("#task-name", "fill_the_bowl")
    page.fill("#task-title", "fill the bowl from the cup")
    text = "# fill the bowl\n" + GRAPH.replace("pour_into(bowl)", "pour_onto(bowl)") + "\n"
    page.fill("#aog-text", text)
    problem = page.locator("#problems li")
    expect(problem).to_have_count(1)
    expect(problem).to_contain_text("line 2, column 30: unknown action 'pour_onto'")
    expect(page.locator('#gutter [data-line="2"]')).to_have_class("err")
    expect(page.locator("#save")).to_be_disabled()

    page.fill("#aog-text", "# fill the bowl\n" + GRAPH + "\n")
    expect(page.locator("#problems li")).to_have_count(0)
    expect(page.locator("#parses")).to_have_text("5 parses")
    expect(page.locator("#aog .aog-node").first).to_be_visible()
    expect(page.locator("#carry")).to_contain_text("models must be retrained")
    page.click("#save")
    expect(page.locator("#save-result")).to_contain_text("Saved: fill_the_bowl version 1")

    page.goto("/tasks/fill_the_bowl")
    expect(page.locator("#aog .aog-node").first).to_be_visible()
    page.get_by_role("link", name="Edit AOG").click()
    # The editor opens on the text saved: the macros it uses, then its task statement.
    expect(page.locator("#aog-text")).to_have_value(re.compile(r'task 16 fill_the_bowl "fill'))
    expect(page.locator("#aog-text")).to_have_value(re.compile(r"Reach\(X\) += O\{"))
    edited = page.locator("#aog-text").input_value().replace("place_back(cup)", "hold(cup)")
    page.fill("#aog-text", edited)
    expect(page.locator("#carry")).to_contain_text("the 0 annotations stay on version 1")
    page.click("#save")
    expect(page.locator("#save-result")).to_contain_text("Saved: fill_the_bowl version 2")
