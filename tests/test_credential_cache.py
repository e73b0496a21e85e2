"""Credentials are cached per process with bounded staleness (SECURITY.md).

Two real `aogplan serve` processes on one database: what one revokes, the other refuses once
the bound (`auth_cache_seconds`) has passed, and the one that revoked refuses at once.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from api_helpers import (
    PLAN_BODY,
    api_client,
    make_settings,
    prepare_database,
    start_serve,
    stop_serve,
)
from security_helpers import add_key, add_user, cookie_header, session_cookie
from starlette.requests import Request

from app.config import Settings
from app.errors import ApiError
from app.security import accounts
from app.security.credential_cache import CredentialCache, credentials_changed, local_changes
from app.security.enforce import caller_of

BOUND = 1.0  # the default auth_cache_seconds, what production runs with


@contextlib.contextmanager
def served(settings: Settings) -> Iterator[httpx.Client]:
    """One `aogplan serve` process on `settings`' data directory; yields a client of it."""
    server, base = start_serve(settings, AOGPLAN_AUTH_CACHE_SECONDS=str(BOUND))
    try:
        with httpx.Client(base_url=base, timeout=30) as client:
            yield client
    finally:
        stop_serve(server)


@pytest.fixture
def two_servers(tmp_path) -> Iterator[tuple[Settings, httpx.Client, httpx.Client]]:
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "root", "admin")
    with served(settings) as first, served(settings) as second:
        yield settings, first, second


def _validate(client: httpx.Client, key: str) -> int:
    headers = {"Authorization": f"Bearer {key}"}
    return client.post("/plan/validate", json=PLAN_BODY, headers=headers).status_code


@pytest.mark.slow
def test_a_key_revoked_through_one_server_is_refused_by_the_other(two_servers) -> None:
    settings, first, second = two_servers
    key = add_key(settings, "plan")
    # Both servers have checked the key, and so hold it as valid.
    for _ in range(3):
        assert _validate(first, key) == 200
        assert _validate(second, key) == 200
    cookie, csrf = session_cookie(settings, "root")
    admin = {**cookie_header(cookie), "X-CSRF-Token": csrf}
    key_id = next(k["id"] for k in first.get("/api/keys", headers=admin).json()["data"])
    revoked = first.post(f"/api/keys/{key_id}/revoke", headers=admin)
    assert revoked.status_code == 200, revoked.text
    # The process that revoked: at once.
    assert _validate(first, key) == 401
    time.sleep(BOUND + 0.5)
    refused = second.post(
        "/plan/validate", json=PLAN_BODY, headers={"Authorization": f"Bearer {key}"}
    )
    assert refused.status_code == 401, refused.text
    assert "invalid or revoked API key" in refused.text
    # Another key is unaffected.
    other = add_key(settings, "plan")
    assert _validate(second, other) == 200


@pytest.mark.slow
def test_a_session_ended_through_one_server_ends_on_the_other(two_servers) -> None:
    settings, first, second = two_servers
    add_user(settings, "ann", "annotator")
    signed_out, signed_out_csrf = session_cookie(settings, "ann")
    disabled, _ = session_cookie(settings, "ann")
    for cookie in (signed_out, disabled):
        for server in (first, second):
            who = server.get("/api/session", headers=cookie_header(cookie))
            assert who.status_code == 200 and who.json()["name"] == "ann"
    # Sign out through the first server: the second stops accepting that cookie.
    logout = first.post(
        "/logout",
        headers={**cookie_header(signed_out), "X-CSRF-Token": signed_out_csrf},
        follow_redirects=False,
    )
    assert logout.status_code == 303
    assert first.get("/api/session", headers=cookie_header(signed_out)).status_code == 401
    time.sleep(BOUND + 0.5)
    assert second.get("/api/session", headers=cookie_header(signed_out)).status_code == 401
    assert second.get("/api/session", headers=cookie_header(disabled)).status_code == 200
    # An admin disables the account through the first server: its other session ends too.
    root, root_csrf = session_cookie(settings, "root")
    changed = first.patch(
        "/api/users/ann",
        json={"active": False},
        headers={**cookie_header(root), "X-CSRF-Token": root_csrf},
    )
    assert changed.status_code == 200, changed.text
    time.sleep(BOUND + 0.5)
    assert second.get("/api/session", headers=cookie_header(disabled)).status_code == 401


def test_an_entry_is_trusted_only_for_its_bound_and_a_local_change_empties_the_cache() -> None:
    cache = CredentialCache(seconds=0.2)
    now = time.monotonic()
    cache.put("a", "caller a", now, local_changes())
    cache.put("b", "caller b", now - 1.0, local_changes())  # read more than the bound ago
    assert cache.get("a") == "caller a"
    assert cache.get("b") is None
    credentials_changed()
    assert cache.get("a") is None and len(cache) == 0
    # A read that raced a local change is not cached: it may have seen the old row.
    before = local_changes()
    credentials_changed()
    cache.put("c", "caller c", time.monotonic(), before)
    assert cache.get("c") is None
    assert CredentialCache(seconds=0).get("a") is None


def test_requests_that_miss_the_cache_together_share_one_database_read(
    tmp_path, monkeypatch
) -> None:
    """When a key's entry runs out under load, the requests in flight with it wait for one
    lookup instead of each reading the database; a wrong key is a 401 for each of them."""
    settings = make_settings(tmp_path)
    reads: list[str] = []
    original = accounts.lookup_api_key

    def slow_lookup(database: Any, raw: str) -> Any:
        reads.append(raw)
        time.sleep(0.05)  # long enough for every request below to miss the cache meanwhile
        return original(database, raw)

    monkeypatch.setattr(accounts, "lookup_api_key", slow_lookup)
    with api_client(settings, "plan") as client:
        app = client.app

        def request(authorization: str) -> Request:
            headers = [(b"authorization", authorization.encode())]
            scope = {"type": "http", "method": "POST", "path": "/plan", "headers": headers}
            return Request({**scope, "app": app, "query_string": b""})

        async def together(authorization: str, n: int) -> list[Any]:
            calls = (caller_of(request(authorization)) for _ in range(n))
            return await asyncio.gather(*calls, return_exceptions=True)

        callers = asyncio.run(together(client.headers["authorization"], 20))
        assert len(reads) == 1
        assert all(c.kind == "key" and c.scope == "plan" for c in callers)
        refused = asyncio.run(together("Bearer not-a-key", 20))
        assert len(reads) == 2
        assert all(isinstance(e, ApiError) and e.status == 401 for e in refused)
        # Once answered, the next miss reads again (nothing is kept but the cache's entry).
        app.state.credential_cache.clear()
        asyncio.run(together(client.headers["authorization"], 3))
        assert len(reads) == 3

        # A change made by this process while a read is under way (a revocation, say): a
        # request that comes after it does not take the older read's answer.
        async def changed_meanwhile(authorization: str) -> list[Any]:
            first = asyncio.ensure_future(caller_of(request(authorization)))
            await asyncio.sleep(0.02)  # its read has begun
            credentials_changed()
            return await asyncio.gather(first, caller_of(request(authorization)))

        app.state.credential_cache.clear()
        asyncio.run(changed_meanwhile(client.headers["authorization"]))
        assert len(reads) == 5
