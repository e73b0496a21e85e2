"""Browser tests: headless Chromium (Debian's) driving the real service under uvicorn.

One server per session, on 127.0.0.1 and a free port, with a temporary SQLite database and
data directory, its in-process job worker on. Each test builds the data it needs (its own
scenes), so tests never depend on each other's edits. Without /usr/bin/chromium the tests
skip, except in CI (CI=true), where they fail.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from api_helpers import make_settings, prepare_database, uvicorn_server
from ui_helpers import seed_small, session_cookie

from app.config import Settings

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]
VIEWPORT = {"width": 1280, "height": 800}


@dataclass
class Server:
    url: str
    settings: Settings


@pytest.fixture(scope="session")
def chromium_present() -> None:
    if not CHROMIUM.exists():
        reason = f"{CHROMIUM} is not installed (apt-get install chromium)"
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests are required in CI: {reason}")
        pytest.skip(reason)


@pytest.fixture(scope="module")
def browser(server: Server) -> Iterator[object]:
    # Playwright's sync API keeps an event loop running in this thread while it is open, and
    # every asyncio.run() (preparing a database, other test files) fails meanwhile: so it is
    # started after the server, and closed at the end of each module, not of the session.
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        yield chromium
        chromium.close()


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory, chromium_present: None) -> Iterator[Server]:
    data_dir = tmp_path_factory.mktemp("ui-server") / "var"
    settings = make_settings(
        data_dir,
        worker_in_process=True,
        job_poll_seconds=0.2,
        job_heartbeat_seconds=0.5,
        job_lease_seconds=10.0,
        # A training job of 100 epochs then runs at least 5 s: the jobs page, polling once a
        # second, sees its progress bar between empty and full on any machine.
        job_min_epoch_seconds=0.05,
    )
    prepare_database(settings)
    seed_small(settings)
    with uvicorn_server(settings) as url:
        yield Server(url, settings)


@pytest.fixture
def new_context(browser, server: Server):  # type: ignore[no-untyped-def]
    """A factory of signed-in browser contexts at 1280x800 (two for the conflict test)."""
    contexts = []

    def make(username: str = "ui-admin", role: str = "admin"):  # type: ignore[no-untyped-def]
        cookie = session_cookie(server.settings, username, role)
        context = browser.new_context(viewport=VIEWPORT, base_url=server.url)
        context.add_cookies([{**cookie, "url": server.url}])
        context.set_default_timeout(10_000)
        contexts.append(context)
        return context

    yield make
    for context in contexts:
        context.close()


@pytest.fixture
def page(new_context):  # type: ignore[no-untyped-def]
    """A signed-in page whose script errors fail the test."""
    p = new_context().new_page()
    errors: list[str] = []
    p.on("pageerror", lambda exc: errors.append(str(exc)))
    yield p
    assert not errors, f"JavaScript errors on the page: {errors}"
