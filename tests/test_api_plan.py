"""POST /plan and POST /plan/batch: their contract, through real HTTP on the app."""

from __future__ import annotations

import copy
import json
import math

import httpx
import pytest
from api_helpers import (
    CUP_AND_POT,
    PLAN_BODY,
    api_client,
    api_key,
    make_settings,
    prepare_database,
    register_model,
    uvicorn_server,
)
from fastapi.testclient import TestClient

from app.main import create_app
from ml.domain.aog import AtomicAction
from ml.household import load_household


@pytest.fixture(scope="module")
def api_settings(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("plan"), plan_batch_limit=5)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    return settings


@pytest.fixture(scope="module")
def client(api_settings):
    app = create_app(api_settings)
    headers = api_key(api_settings, "plan")
    with TestClient(app, headers=headers, raise_server_exceptions=False) as client:
        yield client


def body_with(**changes):
    body = copy.deepcopy(PLAN_BODY)
    for path, value in changes.items():
        target = body
        *parents, last = path.split("__")
        for part in parents:
            target = target[int(part)] if part.isdigit() else target[part]
        if value is KeyError:
            del target[last]
        else:
            target[last] = value
    return body


def test_a_valid_request_gets_a_plan_per_the_contract(client) -> None:
    response = client.post("/plan", json=PLAN_BODY)
    assert response.status_code == 200, response.text
    body = response.json()
    assert set(body) == {"task", "feasible", "plan", "valid_parse", "decoder", "model"}
    assert body["task"] == "pour_water"
    assert body["decoder"] == "constrained"
    assert body["model"] == {"kind": "action_lstm", "version": 1}
    assert body["plan"], "a plan has at least one step"
    for step in body["plan"]:
        assert set(step) == {"action", "object", "p"}
        assert 0.0 <= step["p"] <= 1.0
    # Constrained decoding: the plan is a parse of the task's AOG, by construction.
    assert body["valid_parse"] is True
    aog = load_household().task("pour_water").aog
    plan = [AtomicAction(s["action"], s["object"]) for s in body["plan"]]
    if body["feasible"]:
        aog.choices_for_plan(plan)  # raises PlanError if the plan left the grammar
    else:
        assert plan == [AtomicAction("task_fail", "task_fail")]


def test_decoder_defaults_to_constrained_and_agent_is_optional(client) -> None:
    body = {"task": "pour_water", "scene": {"objects": CUP_AND_POT["objects"]}}
    response = client.post("/plan", json=body)
    assert response.status_code == 200, response.text
    assert response.json()["decoder"] == "constrained"


def test_the_aog_decoder_answers_with_the_aog_lstm(client) -> None:
    response = client.post("/plan", json=body_with(decoder="aog"))
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["model"] == {"kind": "aog_lstm", "version": 1}
    assert body["decoder"] == "aog"
    assert body["valid_parse"] is True  # a parse's leaves are a parse


def test_greedy_reports_whether_its_plan_is_a_parse(client) -> None:
    response = client.post("/plan", json=body_with(decoder="greedy"))
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["decoder"] == "greedy"
    plan = [AtomicAction(s["action"], s["object"]) for s in body["plan"]]
    aog = load_household().task("pour_water").aog
    try:
        aog.choices_for_plan(plan)
        is_parse = True
    except ValueError:
        is_parse = False
    assert body["valid_parse"] is (is_parse or plan == [AtomicAction("task_fail", "task_fail")])


CUP = "scene__objects__0__"

INVALID = [
    # (changes, the field's location, allowed values that must be named)
    ({"task": "pour_wine"}, ["body", "task"], ["pour_water", "make_tea"]),
    ({CUP + "class": "mug"}, ["body", "scene", "objects", 0, "class"], ["cup", "pot"]),
    (
        {CUP + "attributes": {"colour": "red"}},
        ["body", "scene", "objects", 0, "attributes", "colour"],
        ["content"],
    ),
    (
        {CUP + "attributes": {"content": "milk"}},
        ["body", "scene", "objects", 0, "attributes", "content"],
        ["empty", "water"],
    ),
    ({"decoder": "beam"}, ["body", "decoder"], ["constrained", "greedy", "aog"]),
]


@pytest.mark.parametrize(("changes", "loc", "allowed"), INVALID)
def test_invalid_input_names_the_field_and_the_allowed_values(client, changes, loc, allowed):
    response = client.post("/plan", json=body_with(**changes))
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["code"] == "invalid_request"
    field = error["fields"][0]
    assert field["loc"] == loc
    assert set(allowed) <= set(field["allowed"])
    assert str(loc[-1]) in error["message"]


def test_a_duplicate_class_is_refused(client) -> None:
    body = copy.deepcopy(PLAN_BODY)
    body["scene"]["objects"].append(copy.deepcopy(body["scene"]["objects"][0]))
    response = client.post("/plan", json=body)
    assert response.status_code == 422
    error = response.json()["error"]
    assert error["fields"][0]["loc"] == ["body", "scene", "objects", 2, "class"]
    assert "'cup'" in error["message"] and "one" in error["message"]


def test_a_bbox_outside_the_image_is_refused(client) -> None:
    response = client.post("/plan", json=body_with(**{CUP + "bbox": [0.9, 0.5, 0.3, 0.1]}))
    assert response.status_code == 422
    error = response.json()["error"]
    assert error["fields"][0]["loc"] == ["body", "scene", "objects", 0, "bbox"]
    assert "outside the image" in error["message"]


@pytest.mark.parametrize(
    "raw",
    [
        b'{"task": "pour_water", "scene": {"objects": [{"class": "cup", '
        b'"bbox": [NaN, 0.5, 0.1, 0.1]}]}}',
        b'{"task": "pour_water", "scene": {"objects": [{"class": "cup", '
        b'"bbox": [Infinity, 0.5, 0.1, 0.1]}]}}',
        b'{"task": "pour_water", "scene": {"objects": [{"class": "cup", "bbox": [0.1, 0.5]}]}}',
        b'{"task": "pour_water", "scene": {"objects": []}, "extra": 1}',
        b'{"task": "' + b"x" * 5000 + b'", "scene": {"objects": []}}',
        b'{"task": "pour_water", "scene": ',
        b"[]",
    ],
    ids=["nan", "infinity", "short-bbox", "unknown-field", "long-string", "truncated", "array"],
)
def test_malformed_bodies_are_readable_4xx(client, raw) -> None:
    response = client.post("/plan", content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert error["message"] and error["fields"]


def test_an_oversized_body_is_413(client) -> None:
    response = client.post(
        "/plan",
        content=b'{"task": "' + b"x" * (5 * 1024 * 1024) + b'"}',
        headers={"content-type": "application/json"},
    )
    assert response.status_code == 413
    assert "limit" in response.json()["error"]["message"]


def test_an_infeasible_answer_is_task_fail(tmp_path) -> None:
    settings = make_settings(tmp_path)
    prepare_database(settings)
    register_model(settings, "action_lstm", infeasible=True)
    with api_client(settings, "plan") as client:
        response = client.post("/plan", json=PLAN_BODY)
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["feasible"] is False
    assert [(s["action"], s["object"]) for s in body["plan"]] == [("task_fail", "task_fail")]
    assert body["valid_parse"] is True


def test_no_active_model_is_503_naming_the_job(tmp_path) -> None:
    with api_client(make_settings(tmp_path), "plan") as client:
        response = client.post("/plan", json=PLAN_BODY)
        assert response.status_code == 503
        error = response.json()["error"]
        assert error["code"] == "no_active_model"
        assert "train_action_lstm" in error["message"] and "pipeline" in error["message"]
        response = client.post("/plan", json=body_with(decoder="aog"))
        assert response.status_code == 503
        assert "train_aog_lstm" in response.json()["error"]["message"]
        # Validation comes first: a bad request is a 422 even without a model.
        assert client.post("/plan", json=body_with(task="nope")).status_code == 422


def test_batch_answers_in_order_with_a_per_item_error(client) -> None:
    bad = body_with(**{CUP + "class": "mug"})
    requests = [PLAN_BODY, bad, body_with(decoder="aog"), {"task": "pour_water"}]
    response = client.post("/plan/batch", json={"requests": requests})
    assert response.status_code == 200, response.text
    results = response.json()["results"]
    assert len(results) == 4
    assert results[0]["model"]["kind"] == "action_lstm" and results[0]["task"] == "pour_water"
    assert results[1]["index"] == 1
    assert results[1]["error"]["fields"][0]["loc"] == [
        "body", "requests", 1, "scene", "objects", 0, "class"
    ]  # fmt: skip
    assert "cup" in results[1]["error"]["fields"][0]["allowed"]
    assert results[2]["model"]["kind"] == "aog_lstm"
    assert results[3]["index"] == 3
    assert results[3]["error"]["fields"][0]["loc"] == ["body", "requests", 3, "scene"]


def test_batch_answers_match_single_answers(client) -> None:
    single = client.post("/plan", json=PLAN_BODY).json()
    batch = client.post("/plan/batch", json={"requests": [PLAN_BODY] * 3}).json()["results"]
    for result in batch:
        assert [s["action"] for s in result["plan"]] == [s["action"] for s in single["plan"]]
        for a, b in zip(result["plan"], single["plan"], strict=True):
            assert math.isclose(a["p"], b["p"], rel_tol=1e-4, abs_tol=1e-5)


def test_batch_limits_are_enforced_and_named(client) -> None:
    response = client.post("/plan/batch", json={"requests": [PLAN_BODY] * 6})
    assert response.status_code == 422
    assert "at most 5" in response.json()["error"]["message"]
    response = client.post("/plan/batch", json={"requests": []})
    assert response.status_code == 422
    assert response.json()["error"]["fields"][0]["loc"] == ["body", "requests"]


def test_openapi_documents_plan_with_examples(client) -> None:
    spec = client.get("/openapi.json").json()
    post = spec["paths"]["/plan"]["post"]
    assert {"200", "422", "503"} <= set(post["responses"])
    schemas = spec["components"]["schemas"]
    assert schemas["PlanRequest"]["examples"][0]["task"] == "pour_water"
    assert schemas["PlanResponse"]["examples"][0]["model"]["kind"] == "action_lstm"
    assert "/plan/batch" in spec["paths"]
    assert client.get("/docs").status_code == 200


def test_plan_over_a_real_uvicorn_server(api_settings) -> None:
    with uvicorn_server(api_settings) as base:
        headers = api_key(api_settings, "plan")
        with httpx.Client(base_url=base, headers=headers, timeout=30) as http:
            response = http.post("/plan", content=json.dumps(PLAN_BODY))
            assert response.status_code == 422  # no content-type: not JSON to the API
            response = http.post("/plan", json=PLAN_BODY)
            assert response.status_code == 200, response.text
            assert response.json()["model"]["kind"] == "action_lstm"
            assert http.get("/healthz").json() == {"status": "ok"}


def test_the_demo_setting_opens_plan_without_a_key(api_settings) -> None:
    demo = api_settings.model_copy(update={"plan_requires_key": False})
    with TestClient(create_app(demo)) as client:
        response = client.post("/plan", json=PLAN_BODY)
    assert response.status_code == 200, response.text


def test_a_form_encoded_body_is_told_to_send_json(client) -> None:
    response = client.post(
        "/plan", content=json.dumps(PLAN_BODY), headers={"content-type": "text/plain"}
    )
    assert response.status_code == 422
    assert "Content-Type: application/json" in response.json()["error"]["message"]


def test_docs_list_every_api_route_and_batching_setting(client) -> None:
    from pathlib import Path

    from app.config import Settings

    docs = (Path(__file__).resolve().parents[1] / "docs" / "api.md").read_text()
    # Accounts and keys are documented with the permission matrix, in SECURITY.md.
    elsewhere = ("/api/users", "/api/keys", "/api/session")
    for route in client.app.routes:
        path = getattr(route, "path", "")
        if not getattr(route, "include_in_schema", False) or path.startswith(elsewhere):
            continue
        if path.startswith(("/api/", "/plan", "/healthz", "/readyz")):
            documented = path.replace("{scene_id}", "{id}").replace("{annotation_id}", "{id}")
            documented = documented.replace("{sample_id}", "{id}").replace("{job_id}", "{id}")
            assert documented in docs, f"{path} is missing from docs/api.md"
    for name in Settings.model_fields:
        if name.startswith("plan_"):
            assert name.upper() in docs, f"AOGPLAN_{name.upper()} is missing from docs/api.md"
