"""The accounts layer on both backends (SQLite and, in CI, PostgreSQL): users, sessions,
keys and the login rate limiter are plain rows that behave the same everywhere."""

from __future__ import annotations

import datetime as dt

import pytest

from app.security import accounts

PASSWORD = "a long enough password"


def test_users_sessions_and_keys_round_trip(database) -> None:
    with database.transaction() as session:
        user = accounts.create_user(session, "Ada", PASSWORD, "reviewer")
        token = accounts.start_session(session, user, "10.0.0.1")
        key, raw = accounts.create_api_key(session, "api", "robot", "ada")
    with database.transaction() as session:
        found = accounts.find_session(session, token)
        assert found is not None and found.user.username == "ada"  # names are case-folded
        assert accounts.lookup_api_key(database, raw) == (key.id, key.prefix, "api")
        assert accounts.lookup_api_key(database, raw + "x") is None
        with pytest.raises(ValueError, match="already exists"):
            accounts.create_user(session, "ADA", PASSWORD, "admin")
    with database.transaction() as session:
        accounts.revoke_api_key(session, key.id)
        accounts.end_session(session, token)
    with database.transaction() as session:
        assert accounts.lookup_api_key(database, raw) is None
        assert accounts.find_session(session, token) is None


def test_the_throttle_counts_failures_since_the_last_success(database) -> None:
    with database.transaction() as session:
        accounts.create_user(session, "bob", PASSWORD, "annotator")
    now = dt.datetime.now(dt.UTC)

    def attempt(password: str, at: dt.datetime) -> int:
        with database.transaction() as session:
            try:
                accounts.authenticate(session, "bob", password, "10.0.0.2", now=at)
            except accounts.LoginRefused as refused:
                return refused.status
            return 200

    for i in range(accounts.FREE_FAILURES - 1):
        assert attempt("guess", now + dt.timedelta(seconds=i)) == 401
    assert attempt(PASSWORD, now + dt.timedelta(seconds=10)) == 200  # resets the count
    for i in range(accounts.FREE_FAILURES):
        assert attempt("guess", now + dt.timedelta(seconds=20 + 2 * i)) == 401
    assert attempt(PASSWORD, now + dt.timedelta(seconds=28.5)) == 429  # 1 s after the last
    assert attempt(PASSWORD, now + dt.timedelta(seconds=30)) == 200
