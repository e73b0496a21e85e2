"""Bulk upload in a real browser: several files at once, each with its own outcome."""

from __future__ import annotations

import io

import pytest
from PIL import Image
from playwright.sync_api import expect
from ui_helpers import screenshot

pytestmark = pytest.mark.browser


def png_bytes(color: tuple[int, int, int]) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (64, 48), color).save(buffer, format="PNG")
    return buffer.getvalue()


def test_upload_several_images_with_per_file_errors(page, server) -> None:  # type: ignore[no-untyped-def]
    page.goto("/scenes")
    page.locator("#upload-open").click()
    expect(page.locator("#upload-panel")).to_be_visible()
    page.set_input_files(
        "#upload-files",
        [
            {"name": "kitchen-a.png", "mimeType": "image/png", "buffer": png_bytes((200, 10, 10))},
            {"name": "notes.png", "mimeType": "image/png", "buffer": b"<html>not an image</html>"},
            {"name": "kitchen-b.png", "mimeType": "image/png", "buffer": png_bytes((10, 200, 10))},
        ],
    )
    expect(page.locator("#upload-results .upload-row")).to_have_count(3)
    page.select_option("#upload-split", "val")
    page.locator("#upload-start").click()
    expect(page.locator(".upload-summary")).to_contain_text("2 uploaded, 1 refused")
    rows = page.locator("#upload-results .upload-row")
    expect(rows.nth(0)).to_have_class("upload-row ok")
    expect(rows.nth(1)).to_have_class("upload-row error")
    expect(rows.nth(1)).to_contain_text("PNG, JPEG or WebP")
    expect(rows.nth(2)).to_have_class("upload-row ok")
    screenshot(page, "scenes-upload")
    # The new scenes open in the labeler, in the chosen split, with their file name.
    rows.nth(0).locator("a").click()
    expect(page.locator(".crumbs .badge-split")).to_have_text("val")
    expect(page.locator(".crumb-name")).to_contain_text("kitchen-a.png")
    expect(page.locator("#stage svg image")).to_have_count(1)
