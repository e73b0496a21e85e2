"""POST /plan/validate: a /plan body checked without planning (and without a model)."""

from __future__ import annotations

import copy

import pytest
from api_helpers import PLAN_BODY, api_key, make_settings, prepare_database
from fastapi.testclient import TestClient

from app.main import create_app


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    # No model is registered: validation must not need one.
    settings = make_settings(tmp_path_factory.mktemp("validate"))
    prepare_database(settings)
    return settings


@pytest.fixture(scope="module")
def client(settings):
    with TestClient(
        create_app(settings), headers=api_key(settings, "plan"), raise_server_exceptions=False
    ) as client:
        yield client


def test_a_valid_body_is_valid_without_an_active_model(client) -> None:
    response = client.post("/plan/validate", json=PLAN_BODY)
    assert response.status_code == 200, response.text
    assert response.json() == {"valid": True}
    # /plan itself cannot answer yet: the check really skipped the model.
    assert client.post("/plan", json=PLAN_BODY).status_code == 503
    assert client.app.state.planner.batcher.stats.calls == 0


def test_an_unknown_task_gets_the_same_422_as_plan(client) -> None:
    body = {**PLAN_BODY, "task": "make_coffee"}
    response = client.post("/plan/validate", json=body)
    assert response.status_code == 422
    field = response.json()["error"]["fields"][0]
    assert field["loc"] == ["body", "task"]
    assert "make_coffee" in field["msg"]
    assert "pour_water" in field["allowed"]
    assert response.json() == client.post("/plan", json=body).json()


def _unknown_class(body: dict) -> None:
    body["scene"]["objects"][0]["class"] = "mug"


def _bbox_outside(body: dict) -> None:
    body["scene"]["objects"][0]["bbox"] = [0.9, 0.9, 0.5, 0.5]


def _duplicate_class(body: dict) -> None:
    body["scene"]["objects"].append(copy.deepcopy(body["scene"]["objects"][0]))


def _unknown_decoder(body: dict) -> None:
    body["decoder"] = "beam"


@pytest.mark.parametrize(
    ("change", "loc", "needle"),
    [
        (_unknown_class, ["body", "scene", "objects", 0, "class"], "unknown class 'mug'"),
        (_bbox_outside, ["body", "scene", "objects", 0, "bbox"], "outside the image"),
        (_duplicate_class, ["body", "scene", "objects", 2, "class"], "a second 'cup'"),
        (_unknown_decoder, ["body", "decoder"], "'constrained', 'greedy' or 'aog'"),
    ],
    ids=["unknown class", "bbox outside the image", "duplicate class", "unknown decoder"],
)
def test_a_bad_scene_is_refused_naming_the_field(client, change, loc, needle) -> None:
    body = copy.deepcopy(PLAN_BODY)
    change(body)
    response = client.post("/plan/validate", json=body)
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert needle in error["message"]
    assert [f["loc"] for f in error["fields"]] == [loc]


def test_it_needs_the_same_key_as_plan(settings) -> None:
    with TestClient(create_app(settings), raise_server_exceptions=False) as anonymous:
        response = anonymous.post("/plan/validate", json=PLAN_BODY)
        assert response.status_code == 401
        assert "Bearer" in response.json()["error"]["message"]
    # The demo setting that opens POST /plan opens this one too.
    demo = settings.model_copy(update={"plan_requires_key": False})
    with TestClient(create_app(demo), raise_server_exceptions=False) as anonymous:
        assert anonymous.post("/plan/validate", json=PLAN_BODY).json() == {"valid": True}


def _raw(content: bytes, content_type: str | None = "application/json") -> dict:
    return {"content": content, "headers": {"content-type": content_type} if content_type else {}}


@pytest.mark.parametrize(
    "request_args",
    [
        _raw(b'{"task": "pour_water", "scene": '),  # JSON cut short
        _raw(b"[1, 2]"),  # JSON, not an object
        _raw(b""),  # no body
        _raw(b'{"task": "pour_water"}'),  # no scene
        _raw(b'{"task": "pour_water", "scene": {"objects": []}, "extra": 1}'),
        _raw(b'{"task": 7, "scene": {"objects": []}}'),  # strict: not a string
        _raw(b'{"task": "pour_water", "scene": {"objects": []}}', "text/plain"),
        _raw(b'{"task": "pour_water", "scene": {"objects": []}}', None),
        _raw(b'{"task": "pour_water", "scene": 1}', "application/json; charset=utf-8"),
    ],
)
def test_plan_answers_a_body_it_cannot_read_as_validate_does(client, request_args) -> None:
    # /plan answers a readable body on its own short path (app.routes.plan.PlanRoute);
    # whatever it cannot read goes through FastAPI's handler, as /plan/validate's does.
    plan = client.post("/plan", **request_args)
    validate = client.post("/plan/validate", **request_args)
    assert plan.status_code == validate.status_code
    assert 400 <= plan.status_code < 500, plan.text
    assert plan.json() == validate.json()


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer not-a-key"}])
@pytest.mark.parametrize("body", [PLAN_BODY, {"task": "pour_water"}])
def test_plan_checks_the_key_first_as_validate_does(settings, headers, body) -> None:
    # No key, or an unknown one: the same 401 whether or not the body is valid.
    with TestClient(create_app(settings), headers=headers) as anonymous:
        plan = anonymous.post("/plan", json=body)
        validate = anonymous.post("/plan/validate", json=body)
    assert plan.status_code == validate.status_code == 401
    assert plan.json() == validate.json()
