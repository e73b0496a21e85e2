"""Test helpers of the security tests: people with roles, sessions, keys, and signed-in clients.

Sign-ins go through the real form (`login`), or, where a test needs hundreds of sessions
(the route walk), straight into the sessions table (`session_cookie`): the same rows and the
same signed cookie the form would produce, without an Argon2 hash per request.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi.testclient import TestClient

from app.config import Settings
from app.db import get_database
from app.security import accounts, tokens
from app.security.enforce import SESSION_COOKIE
from app.security.secret import session_secret

PASSWORD = "a long enough password"
ROLES = ("admin", "annotator", "reviewer")


def add_user(settings: Settings, username: str, role: str, password: str = PASSWORD) -> None:
    with get_database(settings).transaction() as session:
        accounts.create_user(session, username, password, role)


def add_key(settings: Settings, scope: str) -> str:
    with get_database(settings).transaction() as session:
        _, raw = accounts.create_api_key(session, scope, name=f"test {scope}")
    return raw


def session_cookie(settings: Settings, username: str) -> tuple[str, str]:
    """A fresh session for `username`: (cookie value, its CSRF token)."""
    with get_database(settings).transaction() as session:
        user = accounts.get_user(session, username)
        assert user is not None, username
        token = accounts.start_session(session, user, "testclient")
    secret = session_secret(settings)
    return tokens.sign_session(secret, token), tokens.csrf_token(secret, token)


def login_form_token(client: TestClient) -> str:
    page = client.get("/login")
    assert page.status_code == 200, page.text
    match = re.search(r'name="csrf_token" value="([^"]+)"', page.text)
    assert match, "the login form has no CSRF field"
    return match.group(1)


def login(client: TestClient, username: str, password: str = PASSWORD, **extra: Any) -> Any:
    """Sign in through the form; returns the response (303 on success)."""
    token = login_form_token(client)
    return client.post(
        "/login",
        data={"username": username, "password": password, "csrf_token": token, **extra},
        follow_redirects=False,
    )


def sign_in(client: TestClient, username: str, password: str = PASSWORD) -> str:
    """Sign in and make the client send the session's CSRF token, as static/api.js does."""
    response = login(client, username, password)
    assert response.status_code == 303, response.text
    csrf = client.get("/api/session").json()["csrf_token"]
    client.headers["X-CSRF-Token"] = csrf
    return csrf


def cookie_header(cookie: str) -> dict[str, str]:
    return {"Cookie": f"{SESSION_COOKIE}={cookie}"}
