"""The AOG-LSTM: config checks, shapes, branch masking (3-way or-nodes too), eq. 2, training."""

from __future__ import annotations

import math

import pytest
import torch
from aog_helpers import household_split, tiny_domain

from ml.domain.errors import ChoiceError
from ml.encode.parses import encode_batch
from ml.encode.plans import IGNORE
from ml.household import load_household
from ml.models import build_model
from ml.models.aog_lstm import AOGLSTM
from ml.models.config import AOGLSTMConfig
from ml.models.ensemble import AOGLSTMEnsemble
from ml.samples import AnnotatedSample
from ml.train.aog_lstm import aog_metrics, train_aog_lstm
from ml.train.loop import TrainingCancelled

KINDS = ["aog_lstm", "aog_lstm_ours"]
SMALL = dict(hidden=32, feature_hidden=32)


def _config(kind: str, **kw) -> AOGLSTMConfig:
    if kind == "aog_lstm":
        return AOGLSTMConfig.paper(**{**SMALL, **kw})
    return AOGLSTMConfig(**{**SMALL, **kw})


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("optimizer", "rmsprop"),
        ("epochs", 0),
        ("hidden", -3),
        ("dropout", 1.0),
        ("lr", 0.0),
        ("l1", -1.0),
        ("ensemble", 0),
        ("scorer_hidden", -1),
        ("select_from", 1.0),
    ],
)
def test_a_bad_config_value_is_refused_by_name(field, value):
    with pytest.raises(ValueError, match=rf"AOGLSTM(Architecture|Training)\.{field}="):
        AOGLSTMConfig(**{field: value})


def test_unknown_config_fields_are_named():
    with pytest.raises(ValueError, match="unknown fields colour"):
        AOGLSTMConfig.from_dict({"colour": "red"})
    assert AOGLSTMConfig.from_dict(AOGLSTMConfig().to_dict()) == AOGLSTMConfig()


def test_the_paper_config_is_the_papers_schedule():
    config = AOGLSTMConfig.paper()
    assert (config.training.optimizer, config.training.lr, config.training.batch_size) == (
        "sgd",
        0.1,
        40,
    )
    assert (
        config.architecture.hidden,
        config.architecture.feature_hidden,
        config.training.momentum,
    ) == (256, 256, 0.9)
    assert config.training.weight_decay == 5e-4


@pytest.mark.parametrize(
    ("kind", "options"),
    [
        ("aog_lstm", {}),
        ("aog_lstm_ours", {}),
        ("aog_lstm_ours", {"lstm_in_scorer": True}),
        ("aog_lstm_ours", {"scorer_hidden": 8}),
    ],
)
def test_forward_shapes_and_loss(kind, options):
    domain = load_household()
    samples = household_split(2, 0)[:10]
    model = build_model(kind, _config(kind, **options), domain, seed=0)
    batch, targets = encode_batch(
        model.codec,
        [s.task for s in samples],
        [s.scene for s in samples],
        [s.choices for s in samples],
    )
    logits, loss = model(batch, targets)
    longest = max(len(s.choices) for s in samples)
    assert logits.shape == (len(samples), longest, 2)  # household or-nodes have 2 branches
    assert targets.shape == (len(samples), longest)
    assert (targets[batch.mask] != IGNORE).all() and (targets[~batch.mask] == IGNORE).all()
    assert loss.ndim == 0 and torch.isfinite(loss)
    # eq. 2: the negative log-likelihood of the annotated branches, padding excluded; the
    # mean per or-node, or (the paper's config) the sum per sample, averaged over the samples
    log_p = logits.log_softmax(-1)
    nll = -log_p[batch.mask].gather(1, targets[batch.mask].unsqueeze(1))
    per_sample = model.config.training.loss_per == "sample"
    assert torch.allclose(loss, nll.sum() / len(samples) if per_sample else nll.mean())
    loss.backward()


@pytest.mark.parametrize("kind", KINDS)
def test_an_or_node_never_gets_probability_on_a_branch_it_lacks(kind, tmp_path):
    domain = tiny_domain(tmp_path / "tiny")
    fill, grab = domain.task("fill").aog, domain.task("grab").aog
    model = build_model(kind, _config(kind), domain, seed=0)
    assert model.max_branches == 3
    scene = household_free_scene(domain)
    # fill: root (2), Reach(cup) (2), the 3-way source choice; grab: root, Reach(cup)
    choices = [(0, 1, 2, 1), (0, 0)]
    batch, targets = encode_batch(model.codec, ["fill", "grab"], [scene, scene], choices)
    with torch.no_grad():
        probs = model(batch, targets)[0].softmax(-1)
    widths = [
        [fill.n_branches(n) for n in fill.walk(choices[0]).or_nodes],
        [grab.n_branches(n) for n in grab.walk(choices[1]).or_nodes],
    ]
    assert widths == [[2, 2, 3, 2], [2, 2]]
    for i, row in enumerate(widths):
        for t, width in enumerate(row):
            assert probs[i, t, width:].sum() == 0  # exactly: the mask, not a small number
            assert probs[i, t, :width].min() > 0
            assert math.isclose(float(probs[i, t, :width].sum()), 1.0, rel_tol=1e-5)


def household_free_scene(domain):
    from ml.domain.scene import Scene

    return Scene.from_dict(
        {
            "objects": [
                {"class": "cup", "bbox": [0.1, 0.5, 0.1, 0.1]},
                {"class": "pot", "bbox": [0.5, 0.5, 0.1, 0.1], "attributes": {"content": "water"}},
                {"class": "tap", "bbox": [0.8, 0.2, 0.1, 0.1]},
            ]
        },
        domain.vocabulary,
    )


def test_bad_samples_are_refused_with_the_reason():
    domain = load_household()
    sample = household_split(1, 0)[0]
    with pytest.raises(ValueError, match="no annotated samples"):
        train_aog_lstm(domain, [], [])
    with pytest.raises(ValueError, match="unknown task 'fly'"):
        train_aog_lstm(domain, [AnnotatedSample("fly", sample.scene, (0,))])
    with pytest.raises(ChoiceError, match="allowed: 0..1"):
        train_aog_lstm(domain, [AnnotatedSample(sample.task, sample.scene, (5,))])


def test_an_ensemble_averages_its_members_distributions():
    domain = load_household()
    samples = household_split(1, 0)[:6]
    model = build_model("aog_lstm_ours", _config("aog_lstm_ours", ensemble=3), domain, seed=0)
    assert isinstance(model, AOGLSTMEnsemble) and len(model.members) == 3
    batch, targets = encode_batch(
        model.codec,
        [s.task for s in samples],
        [s.scene for s in samples],
        [s.choices for s in samples],
    )
    expected = torch.stack([m(batch)[0].softmax(-1) for m in model.members]).mean(0)
    got = model(batch, targets)[0].exp()
    assert torch.allclose(got[batch.mask], expected[batch.mask], atol=1e-6)


class _Recorder:
    def __init__(self, stop_after: int | None = None) -> None:
        self.epochs: list[tuple[int, int, float]] = []
        self.stop_after = stop_after

    def on_epoch(self, epoch, total, loss, metrics):
        self.epochs.append((epoch, total, loss))

    def should_stop(self):
        return self.stop_after is not None and len(self.epochs) >= self.stop_after


def test_training_reports_every_epoch_and_can_be_cancelled():
    domain = load_household()
    train, val = household_split(2, 0), household_split(1, 1)
    recorder = _Recorder()
    train_aog_lstm(
        domain, train, val, _config("aog_lstm_ours", epochs=3), seed=0, callbacks=recorder
    )
    assert [(e, t) for e, t, _ in recorder.epochs] == [(1, 3), (2, 3), (3, 3)]
    stopper = _Recorder(stop_after=2)
    with pytest.raises(TrainingCancelled) as info:
        train_aog_lstm(
            domain, train, val, _config("aog_lstm_ours", epochs=10), seed=0, callbacks=stopper
        )
    assert info.value.epoch == 3 and len(stopper.epochs) == 2


def test_val_checks_early_in_training_do_not_select_the_model():
    """With `select_from` 0.5 of 6 epochs, checked every epoch, the kept model is the best on
    val of the second half, whatever val says of the first; the early checks are recorded."""
    domain = load_household()
    train, val = household_split(2, 0), household_split(1, 1)
    config = _config("aog_lstm_ours", epochs=6, val_every=1, select_from=0.5)
    result = train_aog_lstm(domain, train, val, config, seed=0)
    checks = {h["epoch"]: h["val_sequence_accuracy"] for h in result.history if "val_loss" in h}
    assert sorted(checks) == [1, 2, 3, 4, 5, 6]
    chosen = result.metrics["selected_epochs"][0]
    assert chosen in (4, 5, 6)
    assert checks[chosen] == max(checks[e] for e in (4, 5, 6))
    assert result.metrics["sequence_accuracy"] == checks[chosen]


def test_the_same_seed_trains_the_same_model():
    domain = load_household()
    train = household_split(2, 0)
    config = _config("aog_lstm_ours", epochs=3)
    a = train_aog_lstm(domain, train, (), config, seed=7).model
    b = train_aog_lstm(domain, train, (), config, seed=7).model
    c = train_aog_lstm(domain, train, (), config, seed=8).model
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not all(torch.equal(sa[k], sc[k]) for k in sa)


@pytest.mark.slow
def test_a_small_split_is_learnt_well_above_chance_and_the_paper_config_trains():
    """96 annotations (8 per seen task): "ours" parses held-out scenes far above chance
    (2-way or-nodes: 50%), on unseen tasks too; the paper's model fits its training set."""
    domain = load_household()
    train, val = household_split(8, 1), household_split(4, 2)
    test, unseen = household_split(10, 3), household_split(10, 4, seen=False)
    result = train_aog_lstm(domain, train, val, AOGLSTMConfig(epochs=40), seed=0)
    assert isinstance(result.model, AOGLSTM)
    assert (
        result.metrics["sequence_accuracy"] == aog_metrics(result.model, val)["sequence_accuracy"]
    )
    seen = aog_metrics(result.model, test)
    assert seen["or_node_accuracy"] > 0.9 and seen["sequence_accuracy"] > 0.7, seen
    other = aog_metrics(result.model, unseen)
    assert other["or_node_accuracy"] > 0.9 and other["sequence_accuracy"] > 0.6, other
    # The paper's architecture, with Adam (its SGD schedule needs far more epochs): it fits.
    paper_config = AOGLSTMConfig.paper(epochs=15, optimizer="adam", lr=3e-3, **SMALL)
    paper = train_aog_lstm(domain, train, (), paper_config, seed=0, kind="aog_lstm")
    losses = [h["loss"] for h in paper.history]
    assert losses[-1] < 0.9 * losses[0], losses
