"""API keys: 401 without, 403 with the wrong scope, 200 with the right one; shown once, stored
as a hash, revocable at once; made by an admin (API, page, CLI)."""

from __future__ import annotations

import hashlib
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from api_helpers import make_settings, prepare_database
from fastapi.testclient import TestClient
from security_helpers import add_key, add_user, sign_in
from sqlalchemy import select, text

from app.db import get_database
from app.main import create_app
from app.models import ApiKey

SCENE = {"objects": [{"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12]}]}


@pytest.fixture
def settings(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "root", "admin")
    add_user(settings, "ada", "annotator")
    return settings


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        yield client


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def test_no_key_is_401_wrong_scope_is_403_right_scope_passes(settings, client) -> None:
    plan_key, api_key = add_key(settings, "plan"), add_key(settings, "api")
    assert client.post("/plan", json={}).status_code == 401
    assert client.get("/api/scenes").status_code == 401
    # A plan key reaches /plan (422: the empty body is validated) but not the REST API.
    assert client.post("/plan", json={}, headers=bearer(plan_key)).status_code == 422
    refused = client.get("/api/scenes", headers=bearer(plan_key))
    assert refused.status_code == 403
    assert "scope plan" in refused.json()["error"]["message"]
    # An api key works on the REST API (writes need no CSRF token) and on /plan...
    assert client.get("/api/scenes", headers=bearer(api_key)).status_code == 200
    created = client.post("/api/scenes", json=SCENE, headers=bearer(api_key))
    assert created.status_code == 201, created.text
    assert client.post("/plan", json={}, headers=bearer(api_key)).status_code == 422
    # ...but never on people and keys.
    assert client.get("/api/users", headers=bearer(api_key)).status_code == 403
    assert (
        client.post("/api/keys", json={"scope": "api"}, headers=bearer(api_key)).status_code == 403
    )


@pytest.mark.parametrize(
    "authorization",
    [
        "Bearer aog_not-a-real-key",
        "Bearer ",
        "Basic cm9vdDpwYXNz",
        "aog_bare",
        "Bearer " + "a" * 500,
    ],
)
def test_a_bad_authorization_header_is_401_never_anonymous(client, authorization) -> None:
    # Even where anonymous would pass (the login page is public) a bad key is refused on a
    # checked route, and the message says what to send.
    response = client.get("/api/tasks", headers={"Authorization": authorization})
    assert response.status_code == 401
    assert response.json()["error"]["message"]


def test_an_admin_creates_a_key_it_is_shown_once_and_stored_hashed(settings, client) -> None:
    sign_in(client, "root")
    created = client.post("/api/keys", json={"scope": "plan", "name": "kitchen robot"})
    assert created.status_code == 201, created.text
    key = created.json()["key"]
    assert re.fullmatch(r"aog_[A-Za-z0-9_-]{43}", key)
    listed = client.get("/api/keys").json()["data"]
    assert [k["name"] for k in listed] == ["kitchen robot"]
    assert key not in client.get("/api/keys").text  # never shown again
    assert "key" not in listed[0] and key.startswith(listed[0]["prefix"])
    with get_database(settings).transaction(readonly=True) as session:
        row = session.scalar(select(ApiKey))
        dump = " ".join(str(v) for v in session.execute(text("SELECT * FROM api_keys")).one())
    assert row.key_hash == hashlib.sha256(key.encode()).hexdigest()
    assert key not in dump  # the database holds no usable copy
    client.cookies.clear()
    assert client.post("/plan", json={}, headers=bearer(key)).status_code == 422


def test_revoking_a_key_refuses_its_next_request(settings, client) -> None:
    key = add_key(settings, "api")
    assert client.get("/api/scenes", headers=bearer(key)).status_code == 200
    csrf = sign_in(client, "root")
    key_id = client.get("/api/keys").json()["data"][0]["id"]
    revoked = client.post(f"/api/keys/{key_id}/revoke", headers={"X-CSRF-Token": csrf})
    assert revoked.status_code == 200 and revoked.json()["revoked_at"]
    client.cookies.clear()
    response = client.get("/api/scenes", headers=bearer(key))
    assert response.status_code == 401
    assert "revoked" in response.json()["error"]["message"]
    assert client.post("/api/keys/999/revoke", headers=bearer(key)).status_code == 401


def test_only_admins_manage_keys(settings, client) -> None:
    sign_in(client, "ada")
    response = client.post("/api/keys", json={"scope": "api"})
    assert response.status_code == 403
    assert "annotator" in response.json()["error"]["message"]


def test_the_admin_page_shows_a_new_key_once(settings, client) -> None:
    csrf = sign_in(client, "root")
    page = client.post(
        "/admin/keys", data={"scope": "api", "name": "nightly export", "csrf_token": csrf}
    )
    assert page.status_code == 200
    assert page.headers["cache-control"] == "no-store"
    key = re.search(r'id="new-key">(aog_[^<]+)<', page.text).group(1)
    assert key not in client.get("/admin").text
    # The page's forms carry the session's CSRF token; without it the post is refused.
    del client.headers["X-CSRF-Token"]
    assert client.post("/admin/keys", data={"scope": "api"}).status_code == 403
    client.cookies.clear()
    assert client.get("/api/scenes", headers=bearer(key)).status_code == 200


def test_nothing_returns_a_hash(settings, client) -> None:
    """No endpoint hands out password hashes or key hashes, whatever it is asked."""
    add_key(settings, "api")
    with get_database(settings).transaction(readonly=True) as session:
        secrets = list(session.scalars(text("SELECT password_hash FROM users")))
        secrets += list(session.scalars(text("SELECT key_hash FROM api_keys")))
    assert len(secrets) == 3
    sign_in(client, "root")
    for path in (
        "/api/users",
        "/api/keys",
        "/api/session",
        "/admin",
        "/api/users?sort=password_hash",
    ):
        body = client.get(path).text
        assert "$argon2" not in body and not any(secret in body for secret in secrets), path
    # Filters and sorts are allow-lists: asking to sort or filter by a secret is a 422.
    for query in ("sort=password_hash", "sort=key_hash", "sort=-password_hash"):
        response = client.get(f"/api/scenes?{query}")
        assert response.status_code == 422, query
        assert "allowed" in response.text


def test_the_cli_prints_a_key_once_and_revokes_it(settings, tmp_path) -> None:
    env = {"AOGPLAN_DATA_DIR": str(settings.data_dir), "PATH": "/usr/bin:/bin"}
    run = [str(Path(sys.executable).parent / "aogplan")]
    made = subprocess.run(
        [*run, "keys", "create", "--scope", "plan", "--name", "robot"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    key = made.stdout.strip()
    assert re.fullmatch(r"aog_[A-Za-z0-9_-]{43}", key), made.stdout
    assert "shown only now" in made.stderr
    listing = subprocess.run(
        [*run, "keys", "list"], env=env, capture_output=True, text=True, check=True
    ).stdout
    assert key not in listing and key[:10] in listing and "robot" in listing
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        assert client.post("/plan", json={}, headers=bearer(key)).status_code == 422
        key_id = listing.split()[0]
        subprocess.run([*run, "keys", "revoke", key_id], env=env, capture_output=True, check=True)
        # Revoked by another process: this one trusts what it checked for at most the bound.
        time.sleep(settings.auth_cache_seconds + 0.2)
        assert client.post("/plan", json={}, headers=bearer(key)).status_code == 401
    bad = subprocess.run(
        [*run, "keys", "create", "--scope", "root"], env=env, capture_output=True, text=True
    )
    assert bad.returncode == 2 and "invalid choice: 'root'" in bad.stderr
