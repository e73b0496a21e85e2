"""POST /plan runs its forward passes with `plan_torch_threads` torch threads (issue 7)."""

from __future__ import annotations

import pytest
import torch
from api_helpers import PLAN_BODY, api_key, make_settings, prepare_database, register_model
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.config import Settings
from app.main import create_app


@pytest.fixture(scope="module")
def settings(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("threads"))
    prepare_database(settings)
    register_model(settings, "action_lstm")
    return settings


@pytest.mark.parametrize("threads", [1, 2])
def test_plan_forward_passes_use_the_configured_thread_count(settings, threads) -> None:
    # torch's count is per thread (OpenMP): what matters is the one in the forward thread.
    seen: list[int] = []
    configured = settings.model_copy(update={"plan_torch_threads": threads})
    with TestClient(create_app(configured), headers=api_key(settings, "plan")) as client:
        batcher = client.app.state.planner.batcher
        original = batcher.run_batch

        def run_batch(key, payloads):
            results = original(key, payloads)
            seen.append(torch.get_num_threads())
            return results

        batcher.run_batch = run_batch
        for _ in range(2):
            response = client.post("/plan", json=PLAN_BODY)
            assert response.status_code == 200, response.text
    assert seen == [threads, threads]


def test_the_default_is_one_thread_and_zero_is_refused() -> None:
    assert Settings().plan_torch_threads == 1
    with pytest.raises(ValidationError, match="plan_torch_threads"):
        Settings(plan_torch_threads=0)
