"""/api/annotations: choices validated against the task's AOG, the plan in every response,
optimistic versions, filters; and /api/tasks (the AOG as JSON, its or-nodes in order)."""

from __future__ import annotations

import pytest
from api_helpers import CUP_AND_POT, api_client, make_settings

from ml.domain.aog import plan_strings
from ml.household import load_household

AOG = load_household().task("pour_water").aog


@pytest.fixture
def client(tmp_path):
    with api_client(make_settings(tmp_path)) as client:
        yield client


@pytest.fixture
def scene_id(client) -> int:
    response = client.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]})
    assert response.status_code == 201
    return response.json()["id"]


def annotate(client, scene_id, choices, **extra):
    return client.post(
        "/api/annotations",
        json={"scene_id": scene_id, "task": "pour_water", "choices": choices, **extra},
    )


@pytest.mark.parametrize("choices", [AOG.parses()[0], AOG.parses()[-1], [1]])
def test_the_response_carries_the_plan_the_choices_yield(client, scene_id, choices) -> None:
    response = annotate(client, scene_id, choices, annotator="ann", comment="ok")
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["plan"] == plan_strings(AOG.plan(choices))
    assert body["choices"] == choices
    assert body["feasible"] is (choices != [1])  # root branch 1 is task_fail
    assert body["task_version"] == 1 and body["version"] == 1
    assert client.get(f"/api/annotations/{body['id']}").json()["plan"] == body["plan"]


def test_choices_outside_the_aog_name_the_or_node_and_the_allowed_range(client, scene_id):
    response = annotate(client, scene_id, [0, 0, 5])
    assert response.status_code == 422
    error = response.json()["error"]
    assert error["fields"][0]["loc"] == ["body", "choices"]
    assert "EmptyCup" in error["message"] and "0..1" in error["message"]
    incomplete = annotate(client, scene_id, [0, 0])
    assert incomplete.status_code == 422
    assert "incomplete" in incomplete.json()["error"]["message"]


def test_a_plan_can_be_given_instead_of_choices(client, scene_id) -> None:
    choices = AOG.parses()[3]
    plan = plan_strings(AOG.plan(choices))
    response = client.post(
        "/api/annotations", json={"scene_id": scene_id, "task": "pour_water", "plan": plan}
    )
    assert response.status_code == 201, response.text
    assert response.json()["choices"] == choices
    off_grammar = client.post(
        "/api/annotations",
        json={"scene_id": scene_id, "task": "pour_water", "plan": ["clean(board)"]},
    )
    assert off_grammar.status_code == 422


def test_unknown_task_names_the_allowed_tasks(client, scene_id) -> None:
    response = client.post(
        "/api/annotations", json={"scene_id": scene_id, "task": "fly", "choices": [1]}
    )
    assert response.status_code == 422
    field = response.json()["error"]["fields"][0]
    assert field["loc"] == ["body", "task"] and "pour_water" in field["allowed"]


def test_saving_over_an_annotation_needs_its_version(client, scene_id) -> None:
    first = annotate(client, scene_id, AOG.parses()[0]).json()
    again = annotate(client, scene_id, [1])  # no version: someone else's work is not overwritten
    assert again.status_code == 409
    assert again.json()["error"]["detail"]["current"]["annotation"]["version"] == 1
    updated = client.put(
        f"/api/annotations/{first['id']}", json={"version": 1, "choices": [1], "comment": "fail"}
    )
    assert updated.status_code == 200, updated.text
    assert updated.json()["plan"] == ["task_fail(task_fail)"] and updated.json()["version"] == 2
    stale = client.put(f"/api/annotations/{first['id']}", json={"version": 1, "choices": [1]})
    assert stale.status_code == 409
    current = stale.json()["error"]["detail"]["current"]["annotation"]
    assert current["version"] == 2 and current["comment"] == "fail"


def test_list_filters_by_task_and_scene(client, scene_id) -> None:
    annotate(client, scene_id, [1])
    client.post("/api/annotations", json={"scene_id": scene_id, "task": "make_tea", "choices": [1]})
    assert client.get("/api/annotations").json()["count"] == 2
    page = client.get("/api/annotations", params={"task": "make_tea"}).json()
    assert page["count"] == 1 and page["data"][0]["task"] == "make_tea"
    assert client.get("/api/annotations", params={"scene_id": scene_id + 1}).json()["count"] == 0
    bad = client.get("/api/annotations", params={"task": "nope"})
    assert bad.status_code == 422 and bad.json()["error"]["fields"][0]["loc"] == ["query", "task"]
    assert client.get("/api/scenes", params={"annotated": "true"}).json()["count"] == 1


def test_annotating_a_missing_scene_is_404(client) -> None:
    assert annotate(client, 12345, [1]).status_code == 404


def test_tasks_list_and_detail_with_or_nodes_in_order(client, scene_id) -> None:
    annotate(client, scene_id, [1])
    tasks = client.get("/api/tasks").json()
    assert tasks["count"] == 15
    assert [t["index"] for t in tasks["data"]] == list(range(1, 16))
    pour = next(t for t in tasks["data"] if t["name"] == "pour_water")
    assert pour["annotations"] == 1 and pour["seen"] is True
    detail = client.get("/api/tasks/pour_water").json()
    assert [n["index"] for n in detail["or_nodes"]] == list(AOG.or_node_indices)
    assert detail["or_nodes"][0]["label"] == "Task"
    assert detail["or_nodes"][0]["branches"][1] == "task_fail(task_fail)"
    assert len(detail["aog"]["nodes"]) == len(AOG)
    assert detail["parses"] == len(AOG.parses())
    missing = client.get("/api/tasks/fly")
    assert missing.status_code == 404 and "pour_water" in missing.json()["error"]["message"]
