"""The or-node MLP probe of the paper's features: it fits its annotations' decisions, plans
by walking the AOG (always a valid parse), and its CLI refuses bad values before training."""

from __future__ import annotations

import pytest
from aog_helpers import household_split

from ml.household import load_household
from ml.household.benchmark import or_node_mlp
from ml.household.benchmark.or_node_mlp import OrNodeMLPParams, train_or_node_mlp
from ml.metrics import evaluate
from ml.samples import PlanSample


def plan_samples(per_task: int, seed: int) -> list[PlanSample]:
    domain = load_household()
    return [
        PlanSample(s.task, s.scene, tuple(domain.task(s.task).aog.walk(s.choices).plan))
        for s in household_split(per_task, seed)
    ]


def test_the_or_node_mlp_fits_its_decisions_and_plans_valid_parses():
    domain = load_household()
    train = plan_samples(2, 0)
    params = OrNodeMLPParams(hidden=64, epochs=60, noise=0.0, batch_size=8, check_every=20)
    # selected on its own annotations: the epoch that fits them best is kept
    model, record = train_or_node_mlp(domain, train, train, params, seed=0)
    history = record["history"]
    assert [h["epoch"] for h in history] == [20, 40, 60]
    assert history[0]["train_or_node"] < 0.9 <= history[-1]["train_or_node"], history
    assert record["chosen_epoch"] == max(history, key=lambda h: h["val_or_node"])["epoch"]
    got = evaluate(model, domain, train, decoder="aog", with_success=False)
    assert got["valid_parse_rate"] == 1.0
    assert got["sequence_accuracy"] >= 0.9  # the annotations' own plans, walked by argmax


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--epochs", "0"], "--epochs must be >= 1, got 0"),
        (["--noise", "-0.1"], "--noise and --extra must be >= 0"),
    ],
)
def test_the_or_node_mlp_cli_refuses_a_bad_value_before_training(argv, message, capsys):  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit):
        or_node_mlp.main(argv)
    assert message in capsys.readouterr().err
