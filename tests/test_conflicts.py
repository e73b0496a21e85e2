"""Two people on one scene and one annotation (signed-in browsers, as the labeling pages
are): the stale save gets 409 with what changed, nothing is overwritten, and work is filed
under whoever is signed in. And a service killed right after answering a save has the save.
"""

from __future__ import annotations

import signal

import httpx
import pytest
from api_helpers import CUP_AND_POT, make_settings, prepare_database, start_serve, stop_serve
from fastapi.testclient import TestClient
from security_helpers import add_key, add_user, sign_in
from sqlalchemy import select

from app.db import Database
from app.main import create_app
from app.models import Annotation, Scene
from ml.household import load_household

CUP, POT = CUP_AND_POT["objects"]
PARSE = load_household().task("pour_water").aog.parses()[0]


@pytest.fixture
def people(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "alice", "annotator")
    add_user(settings, "bob", "reviewer")
    app = create_app(settings)
    with TestClient(app) as alice, TestClient(app) as bob:
        sign_in(alice, "alice")
        sign_in(bob, "bob")
        yield alice, bob


def test_two_people_saving_one_scene(people) -> None:
    alice, bob = people
    scene = alice.post("/api/scenes", json={"objects": [CUP], "name": "kitchen"}).json()
    # Both open the scene at version 1; Alice saves first (adds the pot)...
    seen_by_bob = bob.get(f"/api/scenes/{scene['id']}").json()
    saved = alice.patch(f"/api/scenes/{scene['id']}", json={"version": 1, "objects": [CUP, POT]})
    assert saved.status_code == 200 and saved.json()["version"] == 2
    # ...then Bob's save from his stale copy (moves the cup) is refused with what changed.
    moved = {**CUP, "bbox": [0.2, 0.5, 0.08, 0.12]}
    stale = bob.patch(
        f"/api/scenes/{scene['id']}",
        json={"version": seen_by_bob["version"], "objects": [moved]},
    )
    assert stale.status_code == 409
    current = stale.json()["error"]["detail"]["current"]["scene"]
    assert current["version"] == 2 and [o["class"] for o in current["objects"]] == ["cup", "pot"]
    # Nothing was overwritten; Bob reloads (version 2) and his save then goes through.
    now = alice.get(f"/api/scenes/{scene['id']}").json()
    assert [o["class"] for o in now["objects"]] == ["cup", "pot"]
    retry = bob.patch(f"/api/scenes/{scene['id']}", json={"version": 2, "objects": [moved, POT]})
    assert retry.status_code == 200 and retry.json()["version"] == 3


def test_two_people_saving_one_annotation(people) -> None:
    alice, bob = people
    scene = alice.post("/api/scenes", json={"objects": [CUP, POT]}).json()
    body = {"scene_id": scene["id"], "task": "pour_water"}
    first = alice.post("/api/annotations", json={**body, "choices": PARSE, "annotator": "bob"})
    assert first.status_code == 201
    # Filed under the signed-in person, not whatever name the body claims.
    assert first.json()["annotator"] == "alice"
    # Bob, who had the page open before Alice saved, creates "his" annotation: 409, not a
    # silent replacement of hers.
    clash = bob.post("/api/annotations", json={**body, "choices": [1]})
    assert clash.status_code == 409
    assert clash.json()["error"]["detail"]["current"]["annotation"]["choices"] == PARSE
    annotation_id = first.json()["id"]
    edit = alice.put(f"/api/annotations/{annotation_id}", json={"version": 1, "comment": "checked"})
    assert edit.status_code == 200 and edit.json()["version"] == 2
    stale = bob.put(f"/api/annotations/{annotation_id}", json={"version": 1, "choices": [1]})
    assert stale.status_code == 409
    current = stale.json()["error"]["detail"]["current"]["annotation"]
    assert current["comment"] == "checked" and current["choices"] == PARSE
    kept = alice.get(f"/api/annotations/{annotation_id}").json()
    assert kept["choices"] == PARSE and kept["annotator"] == "alice"


@pytest.mark.slow
def test_a_restart_loses_no_saved_work(tmp_path) -> None:
    """The service answers a save only once it is committed: SIGKILL right after loses nothing."""
    settings = make_settings(tmp_path)
    prepare_database(settings)
    key = add_key(settings, "api")
    server, base = start_serve(settings)
    try:
        headers = {"Authorization": f"Bearer {key}"}
        with httpx.Client(base_url=base, headers=headers, timeout=30) as http:
            scene = http.post("/api/scenes", json={"objects": [CUP, POT], "name": "autosave"})
            assert scene.status_code == 201, scene.text
            scene_id = scene.json()["id"]
            moved = {**CUP, "bbox": [0.3, 0.5, 0.08, 0.12]}
            saved = http.patch(
                f"/api/scenes/{scene_id}", json={"version": 1, "objects": [moved, POT]}
            )
            assert saved.status_code == 200
            note = http.post(
                "/api/annotations",
                json={"scene_id": scene_id, "task": "pour_water", "choices": PARSE},
            )
            assert note.status_code == 201
        server.send_signal(signal.SIGKILL)  # no shutdown, no flush: only what was committed
        server.wait(timeout=30)
    finally:
        stop_serve(server)
    database = Database(settings.database_url)
    with database.transaction(readonly=True) as session:
        row = session.get(Scene, scene_id)
        assert row.version == 2 and row.objects[0].x == pytest.approx(0.3)
        annotation = session.scalar(select(Annotation).where(Annotation.scene_id == scene_id))
        assert annotation is not None and annotation.choices == PARSE
        assert annotation.annotator == f"key {key[:10]}"
    database.dispose()
    # And a new service serves it as it was.
    with TestClient(create_app(settings), headers={"Authorization": f"Bearer {key}"}) as client:
        assert client.get(f"/api/scenes/{scene_id}").json()["version"] == 2
