"""Signing in and out: hardened cookies, CSRF, rate limits, Argon2, no default password, and
a service that refuses to start in production without a real secret."""

from __future__ import annotations

import datetime as dt
import os
import stat

import pytest
from api_helpers import make_settings, prepare_database
from fastapi.testclient import TestClient
from pydantic import ValidationError
from security_helpers import PASSWORD, add_user, login, login_form_token, sign_in
from sqlalchemy import select

from app.config import Settings
from app.db import get_database
from app.main import create_app
from app.models import LoginAttempt, User
from app.security import accounts
from app.security.bootstrap import login_notice
from app.security.enforce import SESSION_COOKIE
from app.security.secret import session_secret


@pytest.fixture
def settings(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "ada", "annotator")
    add_user(settings, "root", "admin")
    return settings


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        yield client


def set_cookie_of(response, name: str) -> str:
    for header in response.headers.get_list("set-cookie"):
        if header.startswith(f"{name}="):
            return header
    raise AssertionError(f"no Set-Cookie for {name}: {response.headers.get_list('set-cookie')}")


def test_login_sets_an_httponly_samesite_cookie_and_goes_on_to_next(client) -> None:
    response = login(client, "ada", next="/scenes?split=pool")
    assert response.status_code == 303
    assert response.headers["location"] == "/scenes?split=pool"
    cookie = set_cookie_of(response, SESSION_COOKIE).lower()
    assert "httponly" in cookie and "samesite=lax" in cookie and "path=/" in cookie
    assert "secure" not in cookie  # plain http (a laptop demo): Secure would drop the cookie
    me = client.get("/api/session").json()
    assert me["name"] == "ada" and me["role"] == "annotator" and me["kind"] == "user"


def test_over_https_the_cookie_is_secure_and_hsts_is_sent(settings) -> None:
    app = create_app(settings)
    with TestClient(app, base_url="https://aogplan.example") as client:
        response = login(client, "ada")
        assert "secure" in set_cookie_of(response, SESSION_COOKIE).lower()
        assert "max-age" in client.get("/login").headers["strict-transport-security"]


def test_a_wrong_password_and_an_unknown_user_get_the_same_answer(client) -> None:
    wrong = login(client, "ada", "not the password")
    unknown = login(client, "nobody", "not the password")
    assert wrong.status_code == unknown.status_code == 401
    assert (
        "Wrong username or password." in wrong.text
        and "Wrong username or password." in unknown.text
    )
    assert SESSION_COOKIE not in wrong.headers.get("set-cookie", "")
    assert client.get("/api/session").status_code == 401


def test_an_open_redirect_through_next_is_refused(client) -> None:
    for target in ("//evil.example/", "https://evil.example/", "/\\evil.example"):
        client.cookies.clear()
        response = login(client, "ada", next=target)
        assert response.headers["location"] == "/", target


def test_the_login_form_needs_its_csrf_token(client) -> None:
    login_form_token(client)  # the cookie half is set, the field half is missing
    response = client.post("/login", data={"username": "ada", "password": PASSWORD})
    assert response.status_code == 403
    assert "expired or came from another site" in response.text
    forged = client.post(
        "/login", data={"username": "ada", "password": PASSWORD, "csrf_token": "0" * 64}
    )
    assert forged.status_code == 403


def test_anonymous_pages_redirect_to_login_and_the_api_answers_401(client) -> None:
    page = client.get("/scenes?split=pool", follow_redirects=False)
    assert page.status_code == 303
    assert page.headers["location"] == "/login?next=%2Fscenes%3Fsplit%3Dpool"
    api = client.get("/api/scenes")
    assert api.status_code == 401
    assert "sign in or send an API key" in api.json()["error"]["message"]
    assert api.headers["www-authenticate"].startswith("Bearer")


def test_a_state_change_without_the_csrf_token_is_refused(client) -> None:
    csrf = sign_in(client, "ada")
    scene = {"objects": [{"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12]}]}
    del client.headers["X-CSRF-Token"]
    missing = client.post("/api/scenes", json=scene)
    assert missing.status_code == 403 and missing.json()["error"]["code"] == "csrf_failed"
    wrong = client.post("/api/scenes", json=scene, headers={"X-CSRF-Token": "f" * 64})
    assert wrong.status_code == 403
    # Reads need no token; the same write with it goes through.
    assert client.get("/api/scenes").status_code == 200
    ok = client.post("/api/scenes", json=scene, headers={"X-CSRF-Token": csrf})
    assert ok.status_code == 201, ok.text


def test_a_csrf_token_of_another_session_does_not_work(settings, client) -> None:
    sign_in(client, "ada")
    with TestClient(create_app(settings)) as other:
        other_csrf = sign_in(other, "ada")
    scene = {"objects": [{"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12]}]}
    response = client.post("/api/scenes", json=scene, headers={"X-CSRF-Token": other_csrf})
    assert response.status_code == 403


def test_logout_ends_the_session_on_the_server(client) -> None:
    csrf = sign_in(client, "ada")
    cookie = client.cookies[SESSION_COOKIE]
    # A form post with the hidden field (what the Sign out button sends), no header.
    del client.headers["X-CSRF-Token"]
    assert client.post("/logout", follow_redirects=False).status_code == 403
    response = client.post("/logout", data={"csrf_token": csrf}, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == "/login"
    assert client.get("/api/session").status_code == 401
    # The old cookie, replayed, is dead: the session row is gone.
    replay = client.get("/api/session", headers={"Cookie": f"{SESSION_COOKIE}={cookie}"})
    assert replay.status_code == 401


def test_a_tampered_cookie_is_nobody(client) -> None:
    sign_in(client, "ada")
    cookie = client.cookies[SESSION_COOKIE]
    token, _, mac = cookie.rpartition(".")
    client.cookies.clear()
    # The token with its last character changed (to another one: a random token may end in A).
    other = "B" if token.endswith("A") else "A"
    for forged in (f"{token}.{'0' * len(mac)}", f"{token[:-1]}{other}.{mac}", token):
        response = client.get("/api/session", headers={"Cookie": f"{SESSION_COOKIE}={forged}"})
        assert response.status_code == 401, forged


def test_a_new_password_or_disabling_ends_every_session(settings, client) -> None:
    sign_in(client, "ada")
    with get_database(settings).transaction() as session:
        accounts.set_password(session, accounts.get_user(session, "ada"), "another long password")
    assert client.get("/api/session").status_code == 401
    assert login(client, "ada").status_code == 401  # the old password is gone
    sign_in(client, "ada", "another long password")
    with get_database(settings).transaction() as session:
        accounts.set_active(session, accounts.get_user(session, "ada"), False)
    assert client.get("/api/session").status_code == 401
    assert login(client, "ada", "another long password").status_code == 401


def earlier_failures(settings, n: int, *, username=None, address=None) -> None:
    """`n` failed attempts a few minutes ago (each from its own address or for its own user)."""
    at = dt.datetime.now(dt.UTC) - dt.timedelta(minutes=3)
    with get_database(settings).transaction() as session:
        for i in range(n):
            session.add(
                LoginAttempt(
                    username=username or f"sprayed{i}",
                    address=address or f"10.9.0.{i}",
                    at=at,
                    success=False,
                )
            )


def test_a_guessing_client_is_slowed_but_cannot_lock_the_account_out(settings) -> None:
    """Wrong passwords from one client slow that client down (backoff per account and
    client); the right password from another client still signs in at once."""
    # Enough failures a few minutes ago that the backoff (doubling per failure) is at its cap.
    guesses = accounts.FREE_FAILURES + 12
    earlier_failures(settings, guesses, username="ada", address="10.0.0.1")
    with TestClient(create_app(settings), client=("10.0.0.1", 1)) as client:
        slowed = login(client, "ada")  # even the right password, from the guessing client
        assert slowed.status_code == 429
        assert 0 < int(slowed.headers["retry-after"]) <= accounts.RATE_WINDOW.total_seconds()
        assert "Too many failed sign-ins" in slowed.text
    with TestClient(create_app(settings), client=("10.0.1.1", 1)) as client:
        assert login(client, "ada").status_code == 303  # the owner, from elsewhere


def test_the_backoff_doubles_with_each_failure_and_ends_with_a_success(database) -> None:
    with database.transaction() as session:
        accounts.create_user(session, "bob", PASSWORD, "annotator")
    start = dt.datetime.now(dt.UTC)

    def attempt(password: str, at: dt.datetime) -> tuple[int, int | None]:
        with database.transaction() as session:
            try:
                accounts.authenticate(session, "bob", password, "10.0.0.2", now=at)
            except accounts.LoginRefused as refused:
                return refused.status, refused.retry_after
            return 200, None

    at = start
    for _ in range(accounts.FREE_FAILURES):
        assert attempt("guess", at) == (401, None)
    waits = []
    for _ in range(4):
        status, wait = attempt("guess", at)
        assert status == 429
        waits.append(wait)
        at += dt.timedelta(seconds=wait)  # wait as told, then guess wrong again
        assert attempt("guess", at)[0] == 401
    assert waits == [1 + 1, 2 + 1, 4 + 1, 8 + 1]  # whole seconds, rounded up
    assert attempt(PASSWORD, at)[0] == 429  # the backoff holds for the right password too
    at += dt.timedelta(seconds=17)
    assert attempt(PASSWORD, at)[0] == 200  # and a success starts the count again
    assert attempt("guess", at)[0] == 401


def test_logins_are_rate_limited_per_address(settings) -> None:
    # One address spraying many accounts, one guess each: no account reaches its own limit.
    earlier_failures(settings, accounts.FREE_FAILURES_PER_ADDRESS - 1, address="192.0.2.7")
    with TestClient(create_app(settings), client=("192.0.2.7", 1)) as client:
        assert login(client, "someone", "guess").status_code == 401
        assert login(client, "root").status_code == 429
    with TestClient(create_app(settings), client=("192.0.2.8", 1)) as client:
        assert login(client, "root").status_code == 303


def test_behind_a_trusted_proxy_each_client_is_counted_apart(settings) -> None:
    """All requests come from the proxy's address; with `trusted_proxies` the throttle counts
    the client X-Forwarded-For names, and HTTPS at the proxy makes the cookies Secure."""
    behind = settings.model_copy(update={"trusted_proxies": "172.18.0.0/16"})
    proxy = ("172.18.0.2", 1)
    guesses = accounts.FREE_FAILURES + 12
    earlier_failures(settings, guesses, username="ada", address="198.51.100.9")
    with TestClient(create_app(behind), client=proxy) as client:
        client.headers["X-Forwarded-For"] = "198.51.100.9"
        assert login(client, "ada").status_code == 429  # the guessing client
        # HTTPS ended at the proxy: the cookies are Secure and HSTS is sent.
        page = client.get("/login", headers={"X-Forwarded-Proto": "https"})
        assert "secure" in page.headers["set-cookie"].lower()
        assert "strict-transport-security" in page.headers
        client.headers["X-Forwarded-For"] = "203.0.113.5"
        assert login(client, "ada").status_code == 303  # another client behind the same proxy
    # Without the setting the headers are not believed: a client cannot pick its address.
    with TestClient(create_app(settings), client=("198.51.100.9", 1)) as client:
        client.headers["X-Forwarded-For"] = "203.0.113.77"
        assert login(client, "ada").status_code == 429
        page = client.get("/login", headers={"X-Forwarded-Proto": "https"})
        assert "secure" not in page.headers["set-cookie"].lower()
        assert "strict-transport-security" not in page.headers


def test_a_bad_trusted_proxies_setting_is_refused() -> None:
    with pytest.raises(ValueError, match="'proxy.local' is not an IP address or network"):
        Settings(trusted_proxies="10.0.0.1, proxy.local")


def test_passwords_are_stored_as_argon2id_hashes(settings) -> None:
    with get_database(settings).transaction(readonly=True) as session:
        stored = session.scalar(select(User.password_hash).where(User.username == "ada"))
    assert stored.startswith("$argon2id$")
    assert PASSWORD not in stored
    from argon2 import PasswordHasher

    assert PasswordHasher().verify(stored, PASSWORD)


def test_short_passwords_are_refused(settings) -> None:
    with pytest.raises(ValueError, match="at least 10"), get_database(settings).transaction() as s:
        accounts.create_user(s, "bob", "short", "annotator")


def test_a_fresh_service_has_no_account_and_no_default_password(tmp_path) -> None:
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings)) as client:
        with get_database(settings).transaction(readonly=True) as session:
            assert session.scalars(select(User)).all() == []
        for username, password in [("admin", "admin"), ("admin", "password"), ("admin", "")]:
            assert login(client, username, password).status_code in (401, 422)
    notice = login_notice(settings, "http://127.0.0.1:8000", demo=False)
    assert "aogplan users create-admin" in notice


def test_the_first_admin_comes_from_the_environment_once(tmp_path) -> None:
    settings = make_settings(tmp_path, admin_username="boss", admin_password="first start secret")
    with TestClient(create_app(settings)) as client:
        assert login(client, "boss", "first start secret").status_code == 303
    # A later start with another value changes nothing: the variable is read on first start.
    again = make_settings(tmp_path, admin_username="boss", admin_password="second start value")
    with TestClient(create_app(again)) as client:
        assert login(client, "boss", "second start value").status_code == 401
        assert login(client, "boss", "first start secret").status_code == 303


def test_the_demo_prints_a_random_admin_password_once(tmp_path) -> None:
    settings = make_settings(tmp_path)
    first = login_notice(settings, "http://127.0.0.1:8000", demo=True)
    assert "demo admin created" in first
    password = first.split("with password '")[1].split("'")[0]
    assert len(password) >= 12
    second = login_notice(settings, "http://127.0.0.1:8000", demo=True)
    assert password not in second and "sign in at http://127.0.0.1:8000/login" in second
    other = login_notice(make_settings(tmp_path / "other"), "http://x", demo=True)
    assert password not in other  # random per installation
    with TestClient(create_app(settings)) as client:
        assert login(client, "admin", password).status_code == 303


@pytest.mark.parametrize(
    "secret",
    [None, "", "changeme", "development-only-insecure-secret", "too-short-but-random-3f9a"],
)
def test_production_refuses_a_missing_or_placeholder_secret(tmp_path, secret) -> None:
    values = {"environment": "production", "data_dir": tmp_path}
    if secret is not None:
        values["secret_key"] = secret
    with pytest.raises(ValidationError, match="secret_key"):
        Settings(**values)


def test_production_starts_with_a_real_secret(tmp_path) -> None:
    secret = "k3Q9v" * 10
    settings = Settings(environment="production", data_dir=tmp_path, secret_key=secret)
    assert session_secret(settings) == secret
    assert secret not in repr(settings)  # never printed in logs of the settings


def test_outside_production_the_secret_is_random_per_installation_and_kept(tmp_path) -> None:
    a, b = make_settings(tmp_path / "a"), make_settings(tmp_path / "b")
    secret_a = session_secret(a)
    assert len(secret_a) >= 32 and secret_a != session_secret(b)
    assert session_secret(make_settings(tmp_path / "a")) == secret_a  # survives a restart
    mode = stat.S_IMODE(os.stat(tmp_path / "a" / "secret_key").st_mode)
    assert mode == 0o600


def test_jobs_are_filed_under_the_signed_in_person(client) -> None:
    sign_in(client, "root")
    job = client.post("/api/jobs", json={"kind": "train_aog_lstm"})
    assert job.status_code == 201, job.text
    assert job.json()["created_by"] == "root"
