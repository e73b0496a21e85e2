"""The paper's configuration: eq. 2 at the paper's scale, its AOG-LSTM fitting its
annotations with its own SGD, the per-epoch evidence training records, the paper schedule."""

from __future__ import annotations

import pytest
import torch
from aog_helpers import household_split

from app.cli import main
from ml.encode.parses import encode_batch
from ml.household import load_household
from ml.household.benchmark.paper_config import PaperConfigSection, answer_in_input
from ml.household.benchmark.schedule import FULL, PAPER
from ml.models import build_model
from ml.models.aog_lstm import branch_nll
from ml.models.config import AOGLSTMConfig
from ml.train.aog_lstm import aog_metrics, train_aog_lstm


def encoded_split(model):  # type: ignore[no-untyped-def]
    """A small household split, and its batch and targets for `model`."""
    samples = household_split(1, 0)
    return samples, encode_batch(
        model.codec,
        [s.task for s in samples],
        [s.scene for s in samples],
        [s.choices for s in samples],
    )


@pytest.mark.parametrize(("field", "value"), [("loss_per", "batch"), ("select_on", "loss")])
def test_an_unknown_loss_scale_or_selection_is_refused_with_the_allowed_ones(field, value):
    with pytest.raises(ValueError, match=f"AOGLSTMTraining.{field}='{value}': allowed: "):
        AOGLSTMConfig(**{field: value})


def test_the_paper_config_sums_eq_2_over_each_samples_or_nodes():
    domain = load_household()
    config = AOGLSTMConfig.paper(hidden=16, feature_hidden=16)
    assert (config.training.loss_per, config.training.select_on) == ("sample", "or_node")
    model = build_model("aog_lstm", config, domain, seed=0)
    samples, (batch, targets) = encoded_split(model)
    logits, loss = model(batch, targets)
    per_or_node = branch_nll(logits, targets, "or_node")
    n_or_nodes = int(batch.mask.sum())
    assert n_or_nodes > len(samples)  # several or-nodes a sample: the two scales differ
    assert torch.allclose(loss, per_or_node * n_or_nodes / len(samples))


def test_the_paper_aog_lstm_fits_its_annotations_with_the_papers_sgd_and_records_why():
    """SGD at lr 0.1 with eq. 2 per sample fits the annotations; every epoch records the
    teacher-forced or-node accuracy on train and val, overall and per or-node label."""
    domain = load_household()
    train, val = household_split(2, 0), household_split(1, 1)
    # batches of 8 (not 40): as many SGD steps on 24 samples as the benchmark takes on 215
    config = AOGLSTMConfig.paper(
        hidden=64, feature_hidden=64, epochs=60, batch_size=8, val_every=10
    )
    result = train_aog_lstm(domain, train, val, config, seed=0, kind="aog_lstm")
    history = result.history
    assert [h["epoch"] for h in history] == list(range(1, 61))
    labels = set(aog_metrics(result.model, train)["per_or_node"])
    for h in history:
        assert set(h["train_per_or_node"]) == labels
        assert 0.0 <= h["val_or_node_accuracy"] <= 1.0 and "EmptyCup" in h["val_per_or_node"]
    assert history[-1]["train_or_node_accuracy"] >= 0.95, history[-1]
    assert history[0]["train_or_node_accuracy"] < 0.9
    chosen = result.metrics["selected_epochs"][0]
    assert chosen in {h["epoch"] for h in history if "val_sequence_accuracy" in h}


def test_the_paper_schedule_is_the_papers_epochs_for_its_configuration_only():
    assert PAPER.action_epochs["paper"] == 300 and PAPER.curriculum_k["paper"] == 100
    assert PAPER.small_epochs["paper"] == 300 and PAPER.aog_epochs["paper"] == 300
    for field in ("aog_epochs", "action_epochs", "curriculum_k", "small_epochs"):
        assert getattr(PAPER, field)["ours"] == getattr(FULL, field)["ours"]


def test_quick_and_the_paper_schedule_exclude_each_other(capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit):
        main(["bench", "--quick", "--paper-schedule"])
    assert "not allowed with argument" in capsys.readouterr().err


def test_the_paper_targets_compare_each_in_input_or_node_with_the_mlp():
    assert answer_in_input("EmptyCup") and answer_in_input("O{heat(pot) | ε}")
    assert not answer_in_input("Reach(cup)") and not answer_in_input("AddWater")

    def model(seq: float, decisions: dict[str, float], decoder: str) -> dict:
        errors = {
            k: {"reached": 10, "wrong": round(10 * (1 - a)), "accuracy": a}
            for k, a in decisions.items()
        }
        return {f"test/{decoder}": {"sequence_accuracy": seq, "decision_errors": errors}}

    results = {
        "models": {
            "paper/aog_lstm": model(0.35, {"EmptyCup": 0.9, "Reach(cup)": 0.5}, "aog"),
            "mlp": model(0.1, {"EmptyCup": 1.0, "Reach(cup)": 0.6}, "greedy"),
        },
        "training": {"paper/aog_lstm": {"train": {"or_node_accuracy": 0.99}, "history": []}},
    }
    _, missed = PaperConfigSection(results).targets()
    assert "AOG-LSTM on test, EmptyCup" in missed  # 90% < the MLP's 100%
    assert "AOG-LSTM plans right, test" not in missed  # 35% >= 30%
    assert not any("Reach" in m for m in missed)  # distances are not in the input as a bit


def test_each_model_version_says_which_architecture_it_is(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The stored config names the kind and what it is; the Models page shows it."""
    from api_helpers import api_client, make_settings, register_model

    from app import registry
    from app.db import get_database
    from ml.models import describe

    settings = make_settings(tmp_path)
    with api_client(settings) as client:
        register_model(settings, "aog_lstm")
        with get_database(settings).transaction() as session:
            config = registry.get_version(session, "aog_lstm", 1).config
        assert config["model"] == "aog_lstm_ours"  # what the service trains
        assert config["summary"] == describe("aog_lstm_ours") + " (this one: no LSTM)"
        page = client.get("/models").text
        assert "<code>aog_lstm_ours</code>: ours: a branch scorer" in page


def test_the_paper_aog_lstm_regularises_its_scene_path_only_while_training():
    """Noise on f^I in training only (planning is deterministic), and the penalty the trainer
    adds is config.image_decay times the squared weights of W_fI."""
    domain = load_household()
    config = AOGLSTMConfig.paper(hidden=16, feature_hidden=16)
    assert config.training.image_noise > 0 and config.training.image_decay > 0
    model = build_model("aog_lstm", config, domain, seed=0)
    samples, (batch, targets) = encoded_split(model)
    model.eval()
    assert torch.equal(model(batch, targets)[0], model(batch, targets)[0])
    model.train()
    assert not torch.equal(model(batch, targets)[0], model(batch, targets)[0])
    expected = config.training.image_decay * model.encoder.image.weight.square().sum()
    assert torch.allclose(model.penalty(), expected)
    plain = build_model("aog_lstm", AOGLSTMConfig.paper(image_decay=0.0), domain, seed=0)
    assert float(plain.penalty()) == 0.0


@pytest.mark.parametrize("field", ["image_decay", "image_noise"])
def test_a_negative_scene_path_regulariser_is_refused(field):
    with pytest.raises(ValueError, match=f"AOGLSTMTraining.{field}=-0.1: must be >= 0"):
        AOGLSTMConfig.paper(**{field: -0.1})


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--set", "epochs"], "--set 'epochs': expected FIELD=VALUE"),
        (["--set", "colour=red"], "unknown fields colour"),
        (["--set", "image_noise=-1"], "AOGLSTMTraining.image_noise=-1: must be >= 0"),
    ],
)
def test_the_aog_lstm_screen_refuses_a_bad_field_before_training(argv, message, capsys):  # type: ignore[no-untyped-def]
    from ml.household.benchmark import aog_screen

    with pytest.raises(SystemExit):
        aog_screen.main(argv)
    assert message in capsys.readouterr().err
