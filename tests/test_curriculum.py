"""The curriculum of eq. 6: annotated samples always, generated ones while H < tau."""

from __future__ import annotations

import math

import pytest
from action_helpers import domain, splits, tiny_config

from ml.samples import PlanSample
from ml.train.action_lstm import train_action_lstm
from ml.train.curriculum import Curriculum


def test_inclusion_follows_tau_schedule() -> None:
    curriculum = Curriculum(tau_start=0.2, tau_step=0.2, k_epochs=3)
    uncertainties = [None, 0.1, 0.3, 0.5, 0.65]
    assert curriculum.included(uncertainties, 0).tolist() == [True, True, False, False, False]
    assert curriculum.included(uncertainties, 2).tolist() == [True, True, False, False, False]
    # epoch 3: tau = 0.4 takes in the sample of uncertainty 0.3
    assert curriculum.included(uncertainties, 3).tolist() == [True, True, True, False, False]
    assert curriculum.included(uncertainties, 6).tolist() == [True, True, True, True, False]
    assert curriculum.included(uncertainties, 9).tolist() == [True] * 5


def test_threshold_is_strict_and_paper_defaults() -> None:
    curriculum = Curriculum()
    assert (curriculum.tau_start, curriculum.tau_step, curriculum.k_epochs) == (0.2, 0.2, 100)
    assert curriculum.threshold(99) == pytest.approx(0.2)
    assert curriculum.threshold(100) == pytest.approx(0.4)
    # H < tau, not <=: a sample exactly at the threshold waits for the next step
    assert curriculum.included([0.2], 0).tolist() == [False]


def test_disabled_curriculum_takes_everything_from_the_start() -> None:
    curriculum = Curriculum(enabled=False)
    assert curriculum.threshold(0) == math.inf
    assert curriculum.included([None, 5.0], 0).tolist() == [True, True]


def test_bad_schedule_is_refused_with_its_name() -> None:
    with pytest.raises(ValueError, match="k_epochs"):
        Curriculum(k_epochs=0)


def test_trainer_sees_the_curriculum_samples_per_epoch() -> None:
    data = splits()
    annotated = data["train"][:20]
    # Generated samples with known uncertainties: 10 below 0.2, 10 in [0.2, 0.4), 10 above.
    generated = [
        PlanSample(s.task, s.scene, s.plan, uncertainty=u)
        for s, u in zip(data["val"][:30], [0.1] * 10 + [0.3] * 10 + [0.6] * 10, strict=True)
    ]
    config = tiny_config(epochs=4, curriculum_k=2, eval_every=4)
    result = train_action_lstm(
        domain(), annotated, generated, data["val"][:8], config, seed=0, kind="action_lstm"
    )
    assert [h["n_samples"] for h in result.history] == [30, 30, 40, 40]
    no_cl = tiny_config(epochs=2, curriculum=False, eval_every=2)
    result = train_action_lstm(
        domain(), annotated, generated, data["val"][:8], no_cl, seed=0, kind="action_lstm"
    )
    assert [h["n_samples"] for h in result.history] == [50, 50]
