"""Distillation targets (ml.distill) and the Action-LSTM trained towards them: the teacher's
next-action distribution along a plan is a distribution, is the teacher's own (its parses'
probabilities, marginalised over the parse trie), is certain where the grammar leaves one
way on, and becomes the training target in the proportion `distill` says."""

from __future__ import annotations

import math

import pytest
import torch
from action_helpers import tiny_config
from aog_helpers import tiny_domain, tiny_scene

from ml.distill import STOP, next_action_targets
from ml.encode.parses import encode_batch
from ml.encode.plans import model_spec
from ml.generate import generate_samples
from ml.models import build_model
from ml.models.config import ActionLSTMConfig, AOGLSTMConfig
from ml.samples import PlanSample, PoolItem
from ml.train.action_lstm import EncodedSet, train_action_lstm


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    domain = tiny_domain(tmp_path_factory.mktemp("tiny"))
    model = build_model(
        "aog_lstm_ours", AOGLSTMConfig(hidden=32, feature_hidden=32), domain, seed=4
    )
    pool = [PoolItem(domain.task_names[i % 2], tiny_scene(domain, i), f"p{i}") for i in range(12)]
    generated = generate_samples(model.eval(), domain, pool)
    plans = [PlanSample(g.task, g.scene, g.plan, g.uncertainty, g.sample_id) for g in generated]
    return domain, model, generated, plans


def _by_hand(model, domain, sample: PlanSample, t: int) -> dict[str, float]:
    """The next-action distribution at step t, from teacher-forced parse probabilities."""
    aog = domain.task(sample.task).aog
    parses = aog.parses()
    batch, targets = encode_batch(
        model.codec, [sample.task] * len(parses), [sample.scene] * len(parses), parses
    )
    with torch.no_grad():
        log_p = model(batch, targets)[0].log_softmax(-1)
    picked = log_p.gather(2, targets.clamp(min=0)[..., None])[..., 0]
    weights = (picked * batch.mask).sum(1).exp().tolist()
    mass: dict[str, float] = {}
    prefix = tuple(sample.plan[:t])
    for plan, w in zip(aog.parse_plans(), weights, strict=True):
        if plan[:t] == prefix:
            key = str(plan[t]) if t < len(plan) else STOP
            mass[key] = mass.get(key, 0.0) + w
    total = sum(mass.values())
    return {k: v / total for k, v in mass.items()}


def test_targets_are_the_teachers_distribution_over_next_actions(teacher):
    domain, model, generated, plans = teacher
    targets = next_action_targets(model, domain, plans, batch_size=5)
    assert len(targets) == len(plans)
    for sample, gen, steps in zip(plans, generated, targets, strict=True):
        assert len(steps) == len(sample.plan) + 1  # every action, then stop
        for t, step in enumerate(steps):
            assert math.isclose(sum(p for _, p in step), 1.0, rel_tol=1e-5)
            assert all(p >= 0 for _, p in step)
            own = str(sample.plan[t]) if t < len(sample.plan) else STOP
            assert own in dict(step)  # the label itself is among the teacher's options
            want = _by_hand(model, domain, sample, t)
            assert dict(step).keys() == want.keys()
            for key, p in step:
                assert math.isclose(p, want[key], rel_tol=1e-4, abs_tol=1e-6), (t, key)
        # Step 0 includes the root's choice: task_fail there has the root's fail probability.
        root = dict(steps[0]).get("task_fail(task_fail)", 0.0)
        fail_branch = 1  # both tiny tasks: O{ ... | task_fail }
        assert math.isclose(root, gen.distributions[0][fail_branch], rel_tol=1e-4)
        # Where the grammar leaves one way on (grasp(cup) after move_to(cup)), it is certain.
        for t in range(1, len(sample.plan)):
            if str(sample.plan[t - 1]) == "move_to(cup)":
                assert dict(steps[t]) == pytest.approx({"grasp(cup)": 1.0})


def test_a_task_with_too_many_parses_keeps_its_labels(teacher):
    domain, model, _, plans = teacher
    assert next_action_targets(model, domain, plans[:3], max_parses=1) == [None] * 3


def test_distill_mixes_the_teacher_into_the_training_targets(teacher):
    domain, model, _, plans = teacher
    spec = model_spec(domain)
    targets = next_action_targets(model, domain, plans)
    soft = [PlanSample(p.task, p.scene, p.plan, p.uncertainty, next_actions=t)
            for p, t in zip(plans, targets, strict=True)]  # fmt: skip
    labels_only = plans[:2]  # annotations: no teacher
    assert EncodedSet(domain, spec, soft, distill=0.0).soft is None
    for distill in (1.0, 0.25):
        encoded = EncodedSet(domain, spec, labels_only + soft, distill=distill)
        valid = encoded.seq["atomic"] >= 0
        assert torch.allclose(encoded.soft.sum(-1)[valid], torch.ones(int(valid.sum())))
        assert float(encoded.soft[~valid].abs().sum()) == 0.0  # nothing where padded
        assert not (encoded.soft > 0)[~encoded.allowed].any()  # only what the grammar allows
        for i, sample in enumerate(labels_only + soft):
            for t in range(len(sample.plan) + 1):
                label = int(encoded.seq["atomic"][i, t])
                row = encoded.soft[i, t]
                if i < len(labels_only):
                    assert float(row[label]) == 1.0
                    continue
                teacher_p = dict(sample.next_actions[t])
                own = str(sample.plan[t]) if t < len(sample.plan) else STOP
                want = distill * teacher_p[own] + (1 - distill)
                assert math.isclose(float(row[label]), want, rel_tol=1e-5)


def test_an_action_lstm_trains_towards_the_teacher(teacher):
    domain, model, _, plans = teacher
    targets = next_action_targets(model, domain, plans)
    soft = [PlanSample(p.task, p.scene, p.plan, p.uncertainty, next_actions=t)
            for p, t in zip(plans, targets, strict=True)]  # fmt: skip
    runs = [
        train_action_lstm(
            domain, [], data, soft[:4], tiny_config(epochs=3, curriculum=False, distill=d), seed=0
        )
        for data, d in ((soft, 0.5), (soft, 0.5), (plans, 0.0))
    ]
    first, again, hard = (r.model.state_dict() for r in runs)
    assert all(torch.equal(first[k], again[k]) for k in first)  # seeded
    assert any(not torch.equal(first[k], hard[k]) for k in first)  # the targets mattered
    assert all(math.isfinite(h["loss"]) for h in runs[0].history)


def test_distill_outside_0_to_1_is_refused_by_name():
    with pytest.raises(ValueError, match="distill=1.5: must be <= 1"):
        ActionLSTMConfig(distill=1.5)
    with pytest.raises(ValueError, match="distill=-0.1"):
        ActionLSTMConfig(distill=-0.1)
