"""The paper's baselines (NN, MLP, RNN) and the joint-softmax ablation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from action_helpers import MODEL_CASES, domain, splits, tiny_config

from ml.domain.scene import image_features
from ml.encode.plans import model_spec
from ml.models import build_model
from ml.models.config import ActionLSTMConfig
from ml.models.joint import JointActionLSTM
from ml.models.mlp import MLPBaseline
from ml.models.rnn import RNNBaseline
from ml.planner import Planner
from ml.train.action_lstm import EncodedSet, train_action_lstm


@pytest.mark.parametrize("kind", MODEL_CASES)
def test_every_model_builds_with_defaults(kind: str) -> None:
    model = build_model(kind, ActionLSTMConfig(), domain())
    assert model.kind == kind
    if kind != "nn":
        assert sum(p.numel() for p in model.parameters()) > 0


@pytest.mark.parametrize("kind", ["mlp", "joint", "nn"])
def test_the_papers_baselines_exist_in_its_version_only(kind: str) -> None:
    with pytest.raises(ValueError, match=f"unknown model kind '{kind}_ours'"):
        build_model(f"{kind}_ours", ActionLSTMConfig(), domain())


def test_unknown_kind_is_named() -> None:
    with pytest.raises(ValueError, match="unknown model kind 'gpt'.*action_lstm"):
        build_model("gpt", ActionLSTMConfig(), domain())


def test_nn_returns_the_plan_of_the_nearest_same_task_sample() -> None:
    d = domain()
    train, queries = splits()["train"], splits()["val"][:20]
    model = train_action_lstm(d, train, kind="nn").model
    results = Planner(d, action_model=model).plan_batch([(q.task, q.scene) for q in queries])
    feats = np.stack([image_features(s.scene, d.vocabulary) for s in train])
    for query, result in zip(queries, results, strict=True):
        same = [i for i, s in enumerate(train) if s.task == query.task]
        q = image_features(query.scene, d.vocabulary)
        nearest = min(same, key=lambda i: float(((feats[i] - q) ** 2).sum()))
        assert result.plan == list(train[nearest].plan)


def test_nn_falls_back_to_every_task_for_an_unseen_task() -> None:
    d = domain()
    model = train_action_lstm(d, splits()["train"], kind="nn").model
    unseen = splits()["test_unseen"][:5]
    results = Planner(d, action_model=model).plan_batch([(s.task, s.scene) for s in unseen])
    assert len(results) == 5 and all(r.steps for r in results)


@pytest.mark.parametrize("cls", [MLPBaseline, RNNBaseline, JointActionLSTM])
def test_teacher_forcing_equals_stepping(cls: type) -> None:
    d = domain()
    spec = model_spec(d)
    data = EncodedSet(d, spec, splits()["train"][:5])
    inputs, targets = data.batch(torch.arange(5))
    torch.manual_seed(0)
    model = cls(tiny_config(), spec).eval()
    logits, loss = model(inputs, targets)
    assert torch.isfinite(loss)
    state = model.begin({k: v for k, v in inputs.items() if k in data.features})
    for t in range(inputs["prev_action"].shape[1]):
        scores, state = model.step(state, inputs["prev_action"][:, t], inputs["prev_object"][:, t])
        expected, _ = model.step(
            model.begin({k: v for k, v in inputs.items() if k in data.features}),
            inputs["prev_action"][:, 0],
            inputs["prev_object"][:, 0],
        )
        if t == 0:
            assert torch.allclose(scores, expected, atol=1e-5)
        step_logits = tuple(x[:, t] for x in logits)
        assert torch.allclose(
            scores,
            model._scores(step_logits) if cls is not MLPBaseline else _factored(step_logits),
            atol=1e-5,
        )


def _factored(logits):  # type: ignore[no-untyped-def]
    from ml.models.action_lstm import factored_scores

    return factored_scores(*logits)


def test_rnn_has_no_memory_cell() -> None:
    model = RNNBaseline(tiny_config(), model_spec(domain()))
    assert isinstance(model.rnn, torch.nn.RNN)


def test_joint_softmax_covers_exactly_the_aog_atomic_actions() -> None:
    d = domain()
    spec = model_spec(d)
    leaves = {str(a) for t in d.tasks.values() for a in t.aog.leaves()}
    assert set(spec.atomic_actions) == leaves
    model = JointActionLSTM(tiny_config(), spec).eval()
    assert model.atomic_head.out_features == len(leaves) + 1  # + stop
    results = Planner(d, action_model=model).plan_batch(
        [(s.task, s.scene) for s in splits()["val"][:10]], decoder="greedy"
    )
    for r in results:
        assert {str(a) for a in r.plan} <= leaves
