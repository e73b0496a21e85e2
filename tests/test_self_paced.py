"""Pacing eq. 2 by each decision's loss: a decision whose loss is at or above the epoch's
threshold gets no gradient, the threshold grows by its factor each epoch, the soft weighting
scales a decision's gradient by p(target)^q, and a threshold above every loss trains the
model that plain eq. 2 trains."""

from __future__ import annotations

import pytest
import torch
from aog_helpers import household_split

from ml.encode.plans import IGNORE
from ml.household import load_household
from ml.models.aog_lstm import branch_nll
from ml.models.config import AOGLSTMConfig
from ml.train.aog_lstm import train_aog_lstm
from ml.train.self_paced import paced_nll, threshold_at


def test_a_decision_above_the_threshold_gets_no_gradient():
    # two samples, two or-nodes each (the second of sample 1 is padding); two branches
    logits = torch.tensor(
        [[[2.0, 0.0], [0.0, 0.0]], [[0.0, 3.0], [0.0, 0.0]]], requires_grad=True
    )  # (B=2, T=2, n_b=2)
    targets = torch.tensor([[0, 1], [0, IGNORE]])
    # losses: 0.127 (right, sure), 0.693 (chance), 3.049 (wrong, sure), padding
    loss, admitted = paced_nll(logits, targets, "sample", threshold=1.0)
    assert admitted == 2
    assert torch.isclose(loss, (branch_nll(logits, torch.tensor([[0, 1], [IGNORE] * 2]), "sample")))
    loss.backward()
    grad = logits.grad.abs().sum(-1)  # (B, T)
    assert grad[0, 0] > 0 and grad[0, 1] > 0
    assert grad[1, 0] == 0  # the confidently wrong decision teaches nothing yet
    plain, admitted = paced_nll(logits, targets, "or_node")
    assert admitted == 3 and torch.isclose(plain, branch_nll(logits, targets, "or_node"))


def test_the_soft_weighting_scales_each_decisions_gradient_by_its_probability():
    logits = torch.tensor([[[2.0, 0.0], [0.0, 3.0]]], requires_grad=True)  # (1, 2, 2)
    targets = torch.tensor([[0, 0]])  # the first right, the second wrong
    branch_nll(logits, targets, "sample").backward()
    plain = logits.grad.clone()
    logits.grad = None
    paced_nll(logits, targets, "sample", q=1.0)[0].backward()
    p = torch.softmax(logits.detach(), -1)[0, :, 0]  # p(target) per decision
    assert torch.allclose(logits.grad[0], plain[0] * p[:, None])
    assert p[1] < 0.05  # the contradicted decision keeps under 5% of its gradient


def test_the_threshold_starts_at_self_paced_and_grows_by_its_factor_each_epoch():
    training = AOGLSTMConfig.paper(self_paced=0.5, self_paced_growth=2.0).training
    assert [threshold_at(training, e) for e in (1, 2, 4)] == [0.5, 1.0, 4.0]
    assert threshold_at(AOGLSTMConfig.paper(self_paced=0.0).training, 7) is None


@pytest.mark.parametrize(("field", "value"), [("self_paced", -1.0), ("self_paced_growth", 0.5)])
def test_a_bad_self_paced_schedule_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=f"AOGLSTMTraining.{field}={value}: must be >= "):
        AOGLSTMConfig.paper(**{field: value})


def test_training_records_what_it_admitted_and_a_threshold_above_every_loss_changes_nothing():
    domain = load_household()
    train, val = household_split(1, 0), household_split(1, 1)
    small = dict(hidden=16, feature_hidden=16, epochs=3, batch_size=8, val_every=3)

    def trained(**kw):  # type: ignore[no-untyped-def]
        config = AOGLSTMConfig.paper(**small, **kw)
        return train_aog_lstm(domain, train, val, config, seed=0, kind="aog_lstm")

    plain, everything = trained(), trained(self_paced=1e6)
    for a, b in zip(
        plain.model.state_dict().values(), everything.model.state_dict().values(), strict=True
    ):
        assert torch.allclose(a, b, atol=1e-5)
    assert [h["admitted"] for h in everything.history] == [1.0, 1.0, 1.0]
    assert "admitted" not in plain.history[0]
    nothing = trained(self_paced=1e-9)
    assert [h["admitted"] for h in nothing.history] == [0.0, 0.0, 0.0]
    assert [h["self_paced_threshold"] for h in nothing.history] == [1e-9] * 3
