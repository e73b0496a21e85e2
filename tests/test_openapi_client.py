"""A client generated from /openapi.json with openapi-python-client reads like the API: it
calls `plan(...)` and `plan_batch(...)`, and it plans against a real server."""

from __future__ import annotations

import importlib
import subprocess
import sys
from collections import Counter

import httpx
import pytest
from api_helpers import (
    PLAN_BODY,
    api_key,
    make_settings,
    prepare_database,
    register_model,
    uvicorn_server,
)

from app.main import create_app

pytest.importorskip("openapi_python_client")

PACKAGE = "aogplan_generated_client"


@pytest.fixture(scope="module")
def api_settings(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("client"))
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    return settings


def test_operation_ids_are_the_handler_names_and_unique(api_settings) -> None:
    spec = create_app(api_settings).openapi()
    operations = {
        (method, path): operation["operationId"]
        for path, methods in spec["paths"].items()
        for method, operation in methods.items()
    }
    assert operations[("post", "/plan")] == "plan"
    assert operations[("post", "/plan/batch")] == "plan_batch"
    assert operations[("get", "/api/scenes/{scene_id}")] == "get_scene"
    repeated = [name for name, count in Counter(operations.values()).items() if count > 1]
    assert not repeated, f"operation ids used twice: {repeated}"


def test_a_generated_client_plans_with_plan_and_plan_batch(api_settings, tmp_path) -> None:
    with uvicorn_server(api_settings) as base:
        (tmp_path / "openapi.json").write_text(httpx.get(f"{base}/openapi.json").text)
        # No post hooks: the generator would otherwise run ruff over the generated code.
        (tmp_path / "config.yaml").write_text("post_hooks: []\n")
        generated = subprocess.run(
            [sys.executable, "-m", "openapi_python_client", "generate", "--meta", "none"]
            + ["--path", "openapi.json", "--config", "config.yaml", "--output-path", PACKAGE],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert generated.returncode == 0, generated.stdout + generated.stderr
        assert (tmp_path / PACKAGE / "api" / "plan" / "plan.py").exists()
        assert (tmp_path / PACKAGE / "api" / "plan" / "plan_batch.py").exists()

        sys.path.insert(0, str(tmp_path))
        try:
            client_module = importlib.import_module(PACKAGE)
            plan = importlib.import_module(f"{PACKAGE}.api.plan.plan")
            plan_batch = importlib.import_module(f"{PACKAGE}.api.plan.plan_batch")
            models = importlib.import_module(f"{PACKAGE}.models")
            token = api_key(api_settings, "plan")["Authorization"].removeprefix("Bearer ")
            client = client_module.AuthenticatedClient(base_url=base, token=token, timeout=30)

            answer = plan.sync(client=client, body=models.PlanRequest.from_dict(PLAN_BODY))
            assert isinstance(answer, models.PlanResponse), answer
            assert answer.task == "pour_water" and answer.model.version >= 1
            assert all(0.0 <= step.p <= 1.0 for step in answer.plan)

            unknown = {**PLAN_BODY, "task": "fly_to_the_moon"}
            batch = plan_batch.sync(
                client=client,
                body=models.PlanBatchRequest.from_dict({"requests": [PLAN_BODY, unknown]}),
            )
            assert isinstance(batch, models.PlanBatchResponse), batch
            first, second = batch.results
            assert isinstance(first, models.PlanResponse)
            assert [(s.action, s.object_) for s in first.plan] == [
                (s.action, s.object_) for s in answer.plan
            ]
            assert isinstance(second, models.PlanItemError) and second.index == 1
            assert "fly_to_the_moon" in second.error.message
        finally:
            sys.path.remove(str(tmp_path))
            for name in [m for m in sys.modules if m.split(".")[0] == PACKAGE]:
                del sys.modules[name]
