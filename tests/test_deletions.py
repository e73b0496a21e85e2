"""Deletes: only at the version read, only by whoever may remove that much of other people's
work, and never without a trace (the deletions log keeps what was removed)."""

from __future__ import annotations

import pytest
from api_helpers import CUP_AND_POT, make_settings, prepare_database
from fastapi.testclient import TestClient
from security_helpers import add_key, add_user, sign_in

from app.main import create_app
from ml.household import load_household

CHOICES = load_household().task("pour_water").aog.parses()[0]


@pytest.fixture
def service(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    for name, role in (("ann", "annotator"), ("bea", "annotator"), ("rev", "reviewer")):
        add_user(settings, name, role)
    add_user(settings, "root", "admin")
    return settings


def person(settings, name: str) -> TestClient:
    client = TestClient(create_app(settings))
    client.__enter__()
    sign_in(client, name)
    return client


def test_deleting_a_scene_needs_its_version_and_the_review_permission(service) -> None:
    ann, rev = person(service, "ann"), person(service, "rev")
    scene = ann.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
    made = ann.post(
        "/api/annotations", json={"scene_id": scene["id"], "task": "pour_water", "choices": CHOICES}
    )
    assert made.status_code == 201, made.text

    no_version = rev.delete(f"/api/scenes/{scene['id']}")
    assert no_version.status_code == 422
    assert "version" in no_version.json()["error"]["message"]
    # An annotator cannot take everyone's annotations of a scene with it.
    refused = ann.delete(f"/api/scenes/{scene['id']}", params={"version": scene["version"]})
    assert refused.status_code == 403 and "'review'" in refused.json()["error"]["message"]
    key = TestClient(
        create_app(service), headers={"Authorization": f"Bearer {add_key(service, 'plan')}"}
    )
    key.__enter__()
    assert key.delete(f"/api/scenes/{scene['id']}", params={"version": 1}).status_code == 403
    assert ann.get(f"/api/scenes/{scene['id']}").status_code == 200  # nothing was removed

    assert rev.delete(f"/api/scenes/{scene['id']}", params={"version": 1}).status_code == 204
    assert ann.get(f"/api/scenes/{scene['id']}").status_code == 404

    log = person(service, "root").get("/api/deletions").json()
    [entry] = log["data"]
    assert (entry["kind"], entry["row_id"], entry["deleted_by"]) == ("scene", scene["id"], "rev")
    assert entry["snapshot"]["scene"]["objects"] == scene["objects"]
    [kept] = entry["snapshot"]["annotations"]
    assert (kept["annotator"], kept["choices"]) == ("ann", CHOICES)
    assert rev.get("/api/deletions").status_code == 403  # the log is the admin's


def test_an_annotator_deletes_only_their_own_annotation(service) -> None:
    ann, bea, rev = person(service, "ann"), person(service, "bea"), person(service, "rev")
    scene = ann.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
    body = {"scene_id": scene["id"], "task": "pour_water", "choices": CHOICES}
    annotation = ann.post("/api/annotations", json=body).json()
    path = f"/api/annotations/{annotation['id']}"

    assert bea.delete(path).status_code == 422  # no version
    others = bea.delete(path, params={"version": annotation["version"]})
    assert others.status_code == 403 and "'ann'" in others.json()["error"]["message"]
    assert ann.delete(path, params={"version": 9}).status_code == 409
    assert ann.delete(path, params={"version": annotation["version"]}).status_code == 204

    again = ann.post("/api/annotations", json=body).json()
    path = f"/api/annotations/{again['id']}"
    assert rev.delete(path, params={"version": again["version"]}).status_code == 204
    log = person(service, "root").get("/api/deletions").json()["data"]
    assert [(e["kind"], e["deleted_by"]) for e in log] == [
        ("annotation", "rev"),
        ("annotation", "ann"),
    ]
    assert log[1]["snapshot"]["annotation"]["choices"] == CHOICES
