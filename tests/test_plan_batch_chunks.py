"""POST /plan/batch past one forward pass: chunks plan while the rest is validated, and the
answers come back in order, each the same as POST /plan gives for that body alone."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from api_helpers import PLAN_BODY, api_client, make_settings, prepare_database, register_model

from app.planning import BULK_BATCH_SIZE
from ml.household import load_household
from ml.household.generator import generate


def bodies(n: int, seed: int = 0) -> list[dict]:
    """`n` different /plan bodies over several tasks and the three explicit decoders."""
    domain = load_household()
    rng = np.random.default_rng(seed)
    tasks = list(domain.tasks.values())
    out = []
    for i in range(n):
        task = tasks[i % len(tasks)]
        scene = generate(task, rng)[0]
        decoder = ("constrained", "aog", "greedy")[i % 3]
        out.append({"task": task.name, "scene": scene.to_dict(), "decoder": decoder})
    return out


def same_answer(batched: dict, alone: dict) -> None:
    assert {k: v for k, v in batched.items() if k != "plan"} == {
        k: v for k, v in alone.items() if k != "plan"
    }
    assert [(s["action"], s["object"]) for s in batched["plan"]] == [
        (s["action"], s["object"]) for s in alone["plan"]
    ]
    for a, b in zip(batched["plan"], alone["plan"], strict=True):
        assert math.isclose(a["p"], b["p"], rel_tol=1e-5, abs_tol=1e-6)


@pytest.mark.slow
def test_a_batch_of_several_chunks_answers_in_order_as_single_requests(tmp_path) -> None:
    n = 2 * BULK_BATCH_SIZE + 40
    settings = make_settings(tmp_path, plan_batch_limit=n + 10)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    requests = bodies(n)
    bad = copy.deepcopy(PLAN_BODY)
    bad["scene"]["objects"][0]["class"] = "mug"
    for at in (0, 150, n):  # errors before, between and after the chunks
        requests.insert(at, bad)
    with api_client(settings, "plan") as client:
        response = client.post("/plan/batch", json={"requests": requests})
        assert response.status_code == 200, response.text[:500]
        assert response.headers["content-type"] == "application/json"
        results = response.json()["results"]
        assert len(results) == len(requests)
        for index, (request, result) in enumerate(zip(requests, results, strict=True)):
            if request is bad:
                assert result["index"] == index
                assert result["error"]["code"] == "invalid_request"
                assert result["error"]["detail"] is None  # the documented shape
                continue
            if index % 37 == 0:  # a sample: each single /plan is a request of its own
                same_answer(result, client.post("/plan", json=request).json())
            assert result["task"] == request["task"]
            assert result["decoder"] == request["decoder"]
            if request["decoder"] != "greedy":  # greedy may leave the grammar; these cannot
                assert result["valid_parse"] is True


def test_a_batch_without_the_model_of_some_items_answers_the_others(tmp_path) -> None:
    settings = make_settings(tmp_path)
    prepare_database(settings)
    register_model(settings, "action_lstm")  # no AOG-LSTM
    aog = {**PLAN_BODY, "decoder": "aog"}
    with api_client(settings, "plan") as client:
        mixed = client.post("/plan/batch", json={"requests": [PLAN_BODY, aog, PLAN_BODY]})
        assert mixed.status_code == 200, mixed.text
        first, second, third = mixed.json()["results"]
        assert first["model"]["kind"] == third["model"]["kind"] == "action_lstm"
        assert second["index"] == 1 and second["error"]["code"] == "no_active_model"
        assert "train_aog_lstm" in second["error"]["message"]
        only = client.post("/plan/batch", json={"requests": [aog, aog]})
        assert only.status_code == 503
        assert only.json()["error"]["code"] == "no_active_model"
