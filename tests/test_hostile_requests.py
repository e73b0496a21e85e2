"""Requests a review and a fuzzer found to end in a 500 or to say too much: each is now a 4xx
with a readable body, or says nothing it should not."""

from __future__ import annotations

import json

import httpx
import pytest
from api_helpers import CUP_AND_POT, api_key, make_settings, prepare_database, register_model
from fastapi.testclient import TestClient
from security_helpers import add_user, login_form_token, sign_in
from sqlalchemy import delete

from app.db import Database, get_database
from app.main import MAX_JSON_BYTES, create_app
from app.models import Blob


@pytest.fixture
def service(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "ann", "annotator")
    add_user(settings, "root", "admin")
    return settings


@pytest.fixture
def client(service):
    with TestClient(create_app(service), headers=api_key(service, "api")) as client:
        yield client


def test_non_ascii_csrf_tokens_are_refused_not_a_crash(service) -> None:
    with TestClient(create_app(service), raise_server_exceptions=False) as browser:
        login_form_token(browser)
        login = browser.post(
            "/login",
            data={"username": "ann", "password": "x" * 12, "csrf_token": "é"},
            follow_redirects=False,
        )
        assert login.status_code == 403
        sign_in(browser, "ann")
        header = browser.post(
            "/api/scenes", json={"objects": []}, headers={"X-CSRF-Token": "é".encode("latin-1")}
        )
        assert header.status_code == 403 and "CSRF" in header.json()["error"]["message"]
        # A cookie whose signature part is not ASCII is nobody, not an error.
        raw = httpx.Request("GET", "http://testserver/api/session")
        raw.headers["cookie"] = "aogplan_session=abc.\xe9".encode("latin-1").decode("latin-1")
        nobody = browser.send(raw)
        assert nobody.status_code == 401


def test_a_plan_of_non_ascii_strings_is_a_422(client) -> None:
    scene = client.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
    made = client.post(
        "/api/annotations",
        json={"scene_id": scene["id"], "task": "pour_water", "plan": ["\u0087q"]},
    )
    assert made.status_code == 422
    assert "step 1" in made.json()["error"]["message"]


@pytest.mark.parametrize(
    "path",
    [
        "/scenes/99999999999999999999",
        "/scenes/99999999999999999999/tasks/pour_water",
        "/scenes/1/tasks/pour_water?sample=99999999999999999999",
        "/api/scenes/99999999999999999999",
    ],
)
def test_out_of_range_ids_are_a_422(client, path) -> None:
    assert client.get(path).status_code == 422


def test_names_longer_than_their_columns_are_refused(client) -> None:
    scene = client.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
    body = {"scene_id": scene["id"], "task": "pour_water", "choices": [1], "annotator": "a" * 201}
    too_long = client.post("/api/annotations", json=body)
    assert too_long.status_code == 422 and "annotator" in too_long.json()["error"]["message"]


def test_a_json_route_reads_no_more_than_the_json_limit_whatever_the_content_type(client):
    big = b"x" * (MAX_JSON_BYTES + 1)
    multipart = {"Content-Type": "multipart/form-data; boundary=b"}
    refused = client.post("/api/annotations", content=big, headers=multipart)
    assert refused.status_code == 413
    # The routes that take files still take the larger uploads.
    files = {"file": ("rows.jsonl", b"\n" * (MAX_JSON_BYTES + 1), "application/x-ndjson")}
    assert client.post("/api/import/jsonl", files=files).status_code == 200


def test_an_import_row_names_only_uploaded_images(client, service) -> None:
    """`"image": "aogplan.db"` must not read the database, nor say whether a file exists."""
    row = {"split": "pool", "scene": {"objects": CUP_AND_POT["objects"]}}
    lines = [json.dumps({**row, "image": name}) for name in ("aogplan.db", "secret_key", "nope")]
    files = {"file": ("rows.jsonl", "\n".join(lines).encode(), "application/x-ndjson")}
    report = client.post("/api/import/jsonl", files=files).json()
    reasons = [r["reason"] for r in report["rejected"]]
    assert report["created"] == 0 and len(reasons) == 3
    names = ["aogplan.db", "secret_key", "nope"]
    assert len({reason.replace(name, "") for reason, name in zip(reasons, names, strict=True)}) == 1


def test_readyz_does_not_show_exception_text_or_paths(tmp_path) -> None:
    settings = make_settings(tmp_path)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    # A checkpoint that no longer matches: the cache's reason names its path.
    for checkpoint in (settings.data_dir / "models").rglob("*.pt"):
        checkpoint.write_bytes(b"damaged")
    with get_database(settings).transaction() as session:
        session.execute(delete(Blob))
    with TestClient(create_app(settings)) as client:
        (tmp_path / "not-a-db").mkdir()
        client.app.state.database = Database(f"sqlite:///{tmp_path / 'not-a-db'}")
        response = client.get("/readyz")
    assert response.status_code == 503
    text = response.text
    assert "database unreachable" in text and "did not load" in text
    assert str(tmp_path) not in text and "OperationalError" not in text and ".pt" not in text


def test_disabling_a_person_revokes_the_keys_they_made(service) -> None:
    with TestClient(create_app(service)) as browser:
        sign_in(browser, "root")
        made = browser.post("/api/keys", json={"scope": "api", "name": "robot"}).json()
        key = {"Authorization": f"Bearer {made['key']}"}
        assert browser.get("/api/scenes", headers=key).status_code == 200
        add_user(service, "root2", "admin")
    with TestClient(create_app(service)) as other:
        sign_in(other, "root2")
        assert other.patch("/api/users/root", json={"active": False}).status_code == 200
        assert other.get("/api/scenes", headers=key).status_code == 401
        [listed] = [k for k in other.get("/api/keys").json()["data"] if k["id"] == made["id"]]
        assert listed["revoked_at"] is not None


def test_a_coco_file_name_longer_than_its_column_is_refused(client) -> None:
    coco = {
        "images": [{"id": 1, "file_name": "k" * 300 + ".png", "width": 200, "height": 100}],
        "categories": [{"id": 1, "name": "cup"}],
        "annotations": [],
    }
    files = {"file": ("coco.json", json.dumps(coco).encode(), "application/json")}
    response = client.post("/api/import/coco", files=files)
    assert response.status_code == 200, response.text
    [rejected] = response.json()["rejected"]
    assert "longer than 190" in rejected["reason"]
