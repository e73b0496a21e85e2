"""Signing in and out in a real browser: the redirect to the form, the form itself, the
session cookie the page scripts then use (their writes carry the CSRF header), sign out; and
no Content-Security-Policy violation on the way (our pages run no inline script)."""

from __future__ import annotations

import pytest
from security_helpers import PASSWORD, add_user
from ui_helpers import screenshot

pytestmark = pytest.mark.browser


def test_sign_in_use_the_api_from_the_page_and_sign_out(browser, server) -> None:
    add_user(server.settings, "lena", "annotator")
    context = browser.new_context(viewport={"width": 1280, "height": 800}, base_url=server.url)
    page = context.new_page()
    violations: list[str] = []
    page.on(
        "console",
        lambda m: violations.append(m.text) if "Content Security Policy" in m.text else None,
    )
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    try:
        page.goto("/scenes")
        assert "/login?next=%2Fscenes" in page.url
        page.get_by_label("Username").fill("lena")
        page.get_by_label("Password").fill("wrong password!")
        page.get_by_role("button", name="Sign in").click()
        assert "Wrong username or password" in page.get_by_role("alert").inner_text()
        page.get_by_label("Password").fill(PASSWORD)
        page.get_by_role("button", name="Sign in").click()
        page.wait_for_url("**/scenes")
        cookie = next(c for c in context.cookies() if c["name"] == "aogplan_session")
        assert cookie["httpOnly"] and cookie["sameSite"] == "Lax"
        assert page.evaluate("document.cookie").find("aogplan_session") == -1  # not readable
        # The page's own module (static/api.js) writes with the CSRF header: accepted.
        status = page.evaluate(
            """async () => {
                const {post} = await import('/static/api.js');
                const scene = await post('/api/scenes', {objects: [], name: 'from the page'});
                return scene.name;
            }"""
        )
        assert status == "from the page"
        # A write without the header (what a forged cross-site form would be) is refused.
        forged = page.evaluate(
            """async () => (await fetch('/api/scenes', {method: 'POST',
                headers: {'Content-Type': 'application/json'},
                body: JSON.stringify({objects: []})})).status"""
        )
        assert forged == 403
        screenshot(page, "login-signed-in")
        page.get_by_role("button", name="Sign out").click()
        page.wait_for_url("**/login")
        page.goto("/scenes")
        assert "/login" in page.url
    finally:
        context.close()
    assert violations == [] and errors == []
