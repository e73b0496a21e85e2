"""POST /plan runs its forward passes with `plan_torch_threads` torch threads, and a planner
stays small however many scenes it plans."""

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
def test_plan_forward_passes_use_the_configured_thread_count(
    settings, threads, monkeypatch
) -> None:
    from ml.planner import Planner

    seen: list[int] = []
    original = Planner._plan_batch

    def spy(self, items, decoder):
        seen.append(torch.get_num_threads())  # torch's count in the forward thread, right now
        return original(self, items, decoder)

    monkeypatch.setattr(Planner, "_plan_batch", spy)
    configured = settings.model_copy(update={"plan_torch_threads": threads})
    with TestClient(create_app(configured), headers=api_key(settings, "plan")) as client:
        for _ in range(2):
            response = client.post("/plan", json=PLAN_BODY)
            assert response.status_code == 200, response.text
    assert seen == [threads, threads]


def test_planning_restores_the_calling_threads_count() -> None:
    from api_helpers import CUP_AND_POT, tiny_action_lstm

    from ml.domain.scene import Scene
    from ml.household import load_household
    from ml.planner import Planner

    domain = load_household()
    planner = Planner(domain, action_model=tiny_action_lstm(domain))
    scene = Scene.from_dict(CUP_AND_POT, domain.vocabulary)
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        assert planner.plan_batch([("pour_water", scene)])[0].steps
        assert torch.get_num_threads() == 3
        with pytest.raises(ValueError, match="threads=0"):
            planner.plan_batch([("pour_water", scene)], threads=0)
    finally:
        torch.set_num_threads(before)


def test_the_default_is_one_thread_and_zero_is_refused() -> None:
    assert Settings().plan_torch_threads == 1
    with pytest.raises(ValidationError, match="plan_torch_threads"):
        Settings(plan_torch_threads=0)


def test_a_planner_keeps_no_scene_cache() -> None:
    # A service plans a new scene with every request: the encoder must not hold on to them,
    # or a long-running service would grow for hits it never gets.
    import numpy as np
    from api_helpers import tiny_action_lstm

    import ml.planner
    from ml.household import load_household
    from ml.household.generator import generate

    domain = load_household()
    planner = ml.planner.Planner(domain, action_model=tiny_action_lstm(domain))
    rng = np.random.default_rng(0)
    task = domain.task("pour_water")
    for _ in range(3):
        results = planner.plan_batch([("pour_water", generate(task, rng)[0]) for _ in range(6)])
        assert len(results) == 6
    assert len(planner.scene_encoder._cache) == 0


def test_planning_leaves_the_models_mode_as_it_found_it() -> None:
    from api_helpers import CUP_AND_POT, tiny_action_lstm

    from ml.domain.scene import Scene
    from ml.household import load_household
    from ml.planner import Planner

    domain = load_household()
    model = tiny_action_lstm(domain)
    planner = Planner(domain, action_model=model)
    scene = Scene.from_dict(CUP_AND_POT, domain.vocabulary)
    for training in (True, False):
        model.train(training)
        planner.plan_batch([("pour_water", scene)])
        assert model.training is training
        assert all(m.training is training for m in model.modules())
