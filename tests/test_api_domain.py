"""/api/domain and POST/PUT /api/tasks over real HTTP on a real SQLite file: admins teach the
service a new task and extend the vocabulary; others may not; bad input is a 4xx naming the
line and column, and a refused change stores nothing."""

from __future__ import annotations

import pytest
from api_helpers import CUP_AND_POT, make_settings, prepare_database, register_model
from fastapi.testclient import TestClient
from security_helpers import add_key, add_user, sign_in

from app.main import create_app

NEW_TASK = """Reach(X)   = O{ move_to(X) | ε }
Task(Plan) = O{ Plan | task_fail(task_fail) }
Task(A[ Reach(cup), grasp(cup), Reach(bowl), pour_into(bowl), hold(cup) ])
"""


@pytest.fixture
def settings(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    add_user(settings, "root", "admin")
    add_user(settings, "ann", "annotator")
    return settings


@pytest.fixture
def admin(settings):
    with TestClient(create_app(settings)) as client:
        sign_in(client, "root")
        yield client


def _dashboard_row(client, task: str) -> str:
    page = client.get("/").text
    start = page.index(f'<tr data-task="{task}">')
    return page[start : page.index("</tr>", start)]


def test_only_admins_see_or_change_the_domain(settings):
    with TestClient(create_app(settings)) as client:
        assert client.get("/api/domain").status_code == 401
        sign_in(client, "ann")
        assert client.get("/api/domain").status_code == 403
        assert client.post("/api/tasks", json={}).status_code == 403
        for page in ("/vocabulary", "/tasks/new", "/tasks/make_tea/edit"):
            assert client.get(page).status_code == 403, page
    key = add_key(settings, "api")
    with TestClient(create_app(settings), headers={"Authorization": f"Bearer {key}"}) as client:
        assert client.get("/api/domain").status_code == 403
        assert client.get("/api/tasks").status_code == 200  # reading tasks stays open


def test_get_domain_lists_vocabulary_and_tasks(admin):
    page = admin.get("/vocabulary")
    assert page.status_code == 200 and '<tr data-class="tea_box">' in page.text
    edit = admin.get("/tasks/make_tea/edit")
    assert edit.status_code == 200 and "task 2 make_tea" in edit.text  # the stored text
    body = admin.get("/api/domain").json()
    assert body["name"] == "household" and len(body["tasks"]) == 15
    assert "cup" in body["vocabulary"]["objects"]


def test_validate_names_line_and_column_and_counts_parses(admin):
    bad = NEW_TASK.replace("grasp(cup)", "grab(cup)").replace("hold(cup)", "hold(mug)")
    body = admin.post("/api/domain/validate", json={"aog": bad}).json()
    assert body["valid"] is False
    found = {(p["line"], p["column"], p["message"].split(";")[0]) for p in body["problems"]}
    line = bad.splitlines()[2]
    assert (3, line.index("grab") + 1, "unknown action 'grab'") in found
    assert (3, line.index("mug") + 1, "unknown object 'mug'") in found
    good = admin.post("/api/domain/validate", json={"aog": NEW_TASK}).json()
    assert good["valid"] is True and good["parses"] == 5
    assert good["aog"]["nodes"][0]["type"] == "or"
    syntax = admin.post("/api/domain/validate", json={"aog": "Task(A[ grasp(cup) "}).json()
    assert syntax["problems"][0]["line"] == 1 and "expected ]" in syntax["problems"][0]["message"]
    vocab = admin.post("/api/domain/validate", json={"vocabulary": {"actions": [1]}}).json()
    assert vocab["valid"] is False and any(
        "missing key 'objects'" in p["message"] for p in vocab["problems"]
    )


def test_a_new_task_is_stored_annotated_and_edited_with_versions(admin):
    response = admin.post(
        "/api/tasks",
        json={"name": "serve_bowl", "title": "serve water in the bowl", "aog": NEW_TASK},
    )
    assert response.status_code == 201, response.text
    task = response.json()
    assert task["index"] == 16 and task["version"] == 1 and task["seen"] is False
    assert task["parses"] == 5 and "run the pipeline again" in task["message"]
    assert admin.get("/api/tasks/serve_bowl").json()["parses"] == 5
    # The stored tasks' macros (Task, GetCup, Reach, ...) may be used without defining them.
    reuse = admin.post(
        "/api/tasks",
        json={
            "name": "cup_to_bowl",
            "title": "take the cup to the bowl",
            "aog": "Task(A[ GetCup, Reach(bowl), hold(cup) ])",
        },
    )
    assert reuse.status_code == 201, reuse.text
    assert reuse.json()["parses"] == 5  # Reach(cup), Reach(bowl), or task_fail

    # The dashboard says how it is learnt: from its AOG alone, until someone annotates it.
    row = _dashboard_row(admin, "serve_bowl")
    assert "learnt from its AOG alone" in row and "unseen" in row

    # The running service knows the task at once: a scene can be annotated for it.
    scene = admin.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
    annotation = admin.post(
        "/api/annotations", json={"scene_id": scene["id"], "task": "serve_bowl", "choices": [1]}
    )
    assert annotation.status_code == 201, annotation.text
    assert "learnt from its AOG alone" not in _dashboard_row(admin, "serve_bowl")

    assert (
        admin.post(
            "/api/tasks", json={"name": "serve_bowl", "title": "again", "aog": NEW_TASK}
        ).status_code
        == 409
    )

    edited = NEW_TASK.replace("hold(cup)", "place_back(cup)")
    stale = admin.put("/api/tasks/serve_bowl", json={"version": 2, "aog": edited})
    assert stale.status_code == 409 and "version 1, not 2" in stale.json()["error"]["message"]
    saved = admin.put("/api/tasks/serve_bowl", json={"version": 1, "aog": edited})
    assert saved.status_code == 200, saved.text
    body = saved.json()
    # The task_fail annotation's plan is still a parse of the new graph: it is carried over.
    assert body["version"] == 2 and body["created"] is True
    assert body["carried"] == {"annotations": 1, "carried_over": 1, "not_carried_over": 0}
    same = admin.put("/api/tasks/serve_bowl", json={"version": 2, "aog": edited}).json()
    assert same["created"] is False and same["version"] == 2


def test_bad_task_text_is_a_422_that_stores_nothing(admin):
    response = admin.post(
        "/api/tasks", json={"name": "broken", "title": "broken", "aog": "Task(A[ grab(cup) ])"}
    )
    assert response.status_code == 422
    error = response.json()["error"]
    assert "aog:1:" in error["message"] and "unknown action 'grab'" in error["message"]
    assert error["fields"][0]["line"] == 1
    assert admin.get("/api/tasks/broken").status_code == 404
    for body in (
        {"name": "bad name", "title": "x", "aog": NEW_TASK},
        {"name": "ok", "title": 'a "quoted" title', "aog": NEW_TASK},
        {"name": "ok", "title": "x", "aog": ""},
        {"name": "ok", "title": "x", "aog": NEW_TASK, "index": 3},
    ):
        assert admin.post("/api/tasks", json=body).status_code in (409, 422), body
    assert len(admin.get("/api/tasks").json()["data"]) == 15


def test_the_vocabulary_grows_and_removing_what_is_used_is_refused(admin):
    vocab = admin.get("/api/domain").json()["vocabulary"]
    removed = {**vocab, "objects": [o for o in vocab["objects"] if o != "bowl"]}
    removed["classes"] = {c: a for c, a in vocab["classes"].items() if c != "bowl"}
    response = admin.put("/api/domain/vocabulary", json=removed)
    assert response.status_code == 409
    assert "object 'bowl' is used by" in response.json()["error"]["message"]
    assert "task versions" in response.json()["error"]["message"]

    grown = {
        **vocab,
        "actions": [*vocab["actions"], "stir"],
        "objects": [*vocab["objects"], "spoon"],
    }
    grown["classes"] = {**vocab["classes"], "spoon": {"state": ["clean", "dirty"]}}
    response = admin.put("/api/domain/vocabulary", json=grown)
    assert response.status_code == 200, response.text
    assert "spoon" in admin.get("/api/domain").json()["vocabulary"]["classes"]
    # The service validates scenes against the new vocabulary at once.
    scene = {
        "objects": [
            {"class": "spoon", "bbox": [0.1, 0.1, 0.1, 0.1], "attributes": {"state": "dirty"}}
        ]
    }
    assert admin.post("/api/scenes", json=scene).status_code == 201

    broken = {**grown, "actions": ["move_to", "move_to"]}
    response = admin.put("/api/domain/vocabulary", json=broken)
    assert response.status_code == 422 and "duplicate action 'move_to'" in response.text


def test_plan_answers_a_new_task_only_once_models_are_retrained(settings):
    register_model(settings, "action_lstm")
    with TestClient(create_app(settings)) as client:
        sign_in(client, "root")
        created = client.post(
            "/api/tasks", json={"name": "serve_bowl", "title": "serve", "aog": NEW_TASK}
        )
        assert created.status_code == 201
        body = {"scene": CUP_AND_POT, "decoder": "constrained"}
        old = client.post("/plan", json={**body, "task": "pour_water"})
        assert old.status_code == 200, old.text  # the loaded model keeps serving its tasks
        new = client.post("/plan", json={**body, "task": "serve_bowl"})
        assert new.status_code == 422
        assert "added since they were trained: retrain" in new.json()["error"]["message"]
