"""Object labeling in a real browser: draw, label, autosave, reload; and the edit conflict."""

from __future__ import annotations

import pytest
from playwright.sync_api import expect
from ui_helpers import add_scene, screenshot

pytestmark = pytest.mark.browser


def drag(page, start: tuple[float, float], end: tuple[float, float]) -> None:  # type: ignore[no-untyped-def]
    """Drag with the mouse between two points given as fractions of the scene image."""
    box = page.locator("#stage svg.scene-svg image").bounding_box()
    x0, y0 = box["x"] + start[0] * box["width"], box["y"] + start[1] * box["height"]
    x1, y1 = box["x"] + end[0] * box["width"], box["y"] + end[1] * box["height"]
    page.mouse.move(x0, y0)
    page.mouse.down()
    page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2, steps=4)
    page.mouse.move(x1, y1, steps=4)
    page.mouse.up()


def test_draw_a_box_label_it_and_reload(page, server) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, seed=11, with_objects=False, name="kitchen 11")
    page.goto(f"/scenes/{scene_id}")
    status = page.locator("#save-status")
    assert status.inner_text() == "Saved"
    assert page.locator("#stage g.box").count() == 0

    drag(page, (0.20, 0.30), (0.45, 0.60))
    assert page.locator("#stage g.box").count() == 1
    # Label it by key: 2 is the second class in canonical order (pot); its states show up.
    page.keyboard.press("2")
    assert page.locator("#stage g.box").get_attribute("data-class") == "pot"
    page.get_by_label("Hot").check()
    assert page.locator("#stage g.box text").text_content() == "pot · temperature: hot"
    # Autosave reaches the server on its own; the state is visible while it happens.
    expect(page.locator("#save-status")).to_have_attribute("data-state", "saved")
    screenshot(page, "label-objects-drawn")

    page.reload()
    boxes = page.locator("#stage g.box")
    assert boxes.count() == 1
    assert boxes.get_attribute("data-class") == "pot"
    assert page.locator("#object-list").inner_text().count("pot") == 1
    assert "temperature: hot" in page.locator("#object-list").inner_text()
    # Undo after the reload has nothing to undo; the box stays.
    assert page.locator("#undo").is_disabled()
    stored = page.request.get(f"/api/scenes/{scene_id}").json()
    # Stored with the class's defaults filled in (content: empty).
    assert [(o["class"], o["attributes"]) for o in stored["objects"]] == [
        ("pot", {"content": "empty", "temperature": "hot"})
    ]
    x, y, w, h = stored["objects"][0]["bbox"]
    assert abs(x - 0.20) < 0.01 and abs(y - 0.30) < 0.01
    assert abs(w - 0.25) < 0.01 and abs(h - 0.30) < 0.01
    screenshot(page, "label-objects-reloaded")


def test_class_search_and_agent_placement(page, server) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, seed=14, with_objects=False)
    page.goto(f"/scenes/{scene_id}")
    drag(page, (0.60, 0.20), (0.80, 0.50))
    page.keyboard.press("/")
    expect(page.locator("#class-search")).to_be_focused()
    page.keyboard.type("wash")
    expect(page.locator("#class-list button")).to_have_count(1)
    page.keyboard.press("Enter")
    assert page.locator("#stage g.box").get_attribute("data-class") == "washing_machine"
    # Keys 1-9 stay shortcuts after the search box hands focus back.
    page.keyboard.press("g")
    expect(page.locator('button[data-mode="agent"]')).to_have_attribute("aria-pressed", "true")
    image = page.locator("#stage svg.scene-svg image").bounding_box()
    page.mouse.click(image["x"] + 0.25 * image["width"], image["y"] + 0.75 * image["height"])
    expect(page.locator("#agent-x")).to_have_value("0.250", timeout=2000)
    expect(page.locator("#save-status")).to_have_attribute("data-state", "saved")
    stored = page.request.get(f"/api/scenes/{scene_id}").json()
    assert stored["objects"][0]["class"] == "washing_machine"
    assert abs(stored["agent"]["x"] - 0.25) < 0.01 and abs(stored["agent"]["y"] - 0.75) < 0.01
    # Typing a value out of range is refused with a message, nothing saved.
    page.fill("#agent-y", "1.7")
    page.keyboard.press("Tab")
    expect(page.locator(".toast-error")).to_contain_text("between 0 and 1")
    expect(page.locator("#agent-y")).to_have_value("0.750")


def test_undo_redo_and_keyboard_only_box(page, server) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, seed=12, with_objects=False)
    page.goto(f"/scenes/{scene_id}")
    page.keyboard.press("n")  # a new box by keyboard, with the current class (cup)
    page.keyboard.press("Shift+ArrowRight")
    assert page.locator("#stage g.box").count() == 1
    x_after_nudge = page.locator("#inspector .bbox-text").inner_text()
    assert x_after_nudge.startswith("x 0.420")
    page.keyboard.press("Control+z")
    assert page.locator("#inspector .bbox-text").inner_text().startswith("x 0.400")
    page.keyboard.press("Control+Shift+z")
    assert page.locator("#inspector .bbox-text").inner_text().startswith("x 0.420")
    page.keyboard.press("Delete")
    assert page.locator("#stage g.box").count() == 0
    # PageUp goes to the previous scene once this one is saved; coming back, it is empty.
    page.keyboard.press("PageUp")
    page.wait_for_url(lambda url: not url.endswith(f"/scenes/{scene_id}"))
    page.goto(f"/scenes/{scene_id}")
    assert page.locator("#stage g.box").count() == 0
    assert page.request.get(f"/api/scenes/{scene_id}").json()["objects"] == []


def test_two_people_edit_the_same_scene_and_the_second_sees_the_conflict(
    new_context, server
) -> None:  # type: ignore[no-untyped-def]
    scene_id = add_scene(server.settings, seed=13)
    first = new_context("ui-ann-1", "annotator").new_page()
    second = new_context("ui-ann-2", "annotator").new_page()
    first.goto(f"/scenes/{scene_id}")
    second.goto(f"/scenes/{scene_id}")
    n_boxes = first.locator("#stage g.box").count()
    assert n_boxes >= 2

    # The first person deletes a box; it is saved.
    first.locator("#object-list button").first.click()
    first.keyboard.press("Delete")
    expect(first.locator("#save-status")).to_have_attribute("data-state", "saved")

    # The second, still on the old version, moves a box: the save is refused, visibly.
    second.locator("#object-list button").first.click()
    second.keyboard.press("ArrowDown")
    expect(second.locator("#save-status")).to_have_attribute("data-state", "conflict")
    overlay = second.locator("#conflict")
    assert overlay.is_visible()
    assert "NOT saved" in overlay.inner_text()
    assert "version 2" in overlay.inner_text()
    assert "They removed" in overlay.inner_text()
    screenshot(second, "label-objects-conflict")

    # Nothing of the first person's work was overwritten: reloading shows their version.
    second.locator("#conflict-reload").click()
    second.wait_for_load_state()
    assert second.locator("#stage g.box").count() == n_boxes - 1
    assert second.locator("#save-status").inner_text() == "Saved"
