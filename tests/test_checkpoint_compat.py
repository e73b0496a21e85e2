"""Checkpoints saved before the model kinds named the architecture (kind "action_lstm" or
"aog_lstm" with config.variant "paper" or "ours") still load, as the kind they name now, and
plan exactly as they did: the service has such model versions stored.

tests/data/checkpoints-variant/ holds tiny untrained models of each kind written by that
code (make.py, run in a checkout of it) and the plans it gave for the first 8 val scenes.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ml.checkpoint import load_checkpoint, read_checkpoint
from ml.household import load_household
from ml.household.dataset import build_samples
from ml.planner import Planner

DATA = Path(__file__).parent / "data" / "checkpoints-variant"
EXPECTED = json.loads((DATA / "expected.json").read_text())
CASES = [
    ("action_lstm-paper", "action_lstm", ("constrained", "greedy")),
    ("action_lstm-ours", "action_lstm_ours", ("constrained", "greedy")),
    ("aog_lstm-paper", "aog_lstm", ("aog",)),
    ("aog_lstm-ours", "aog_lstm_ours", ("aog",)),
]


@pytest.mark.parametrize(("name", "kind", "decoders"), CASES)
def test_a_checkpoint_with_a_variant_loads_as_its_kind_and_plans_as_before(
    name: str, kind: str, decoders: tuple[str, ...]
) -> None:
    payload = read_checkpoint(DATA / f"{name}.pt")
    assert payload["kind"] == kind and "variant" not in payload["config"]
    domain = load_household()
    model = load_checkpoint(DATA / f"{name}.pt", domain)
    assert model.kind == kind
    rows = build_samples(0, splits=("val",))["val"][:8]
    assert [r.id for r in rows] == EXPECTED["items"]
    planner = Planner.for_model(domain, model)
    for decoder in decoders:
        results = planner.plan_batch([(r.task, r.scene) for r in rows], decoder=decoder)
        expected = EXPECTED["plans"][f"{name}/{decoder}"]
        assert [[str(a) for a, _ in r.steps] for r in results] == [
            [a for a, _ in plan] for plan in expected
        ], decoder
        # Probabilities to float32 rounding: kernels differ in the last bits between CPUs.
        got = [[p for _, p in r.steps] for r in results]
        assert got == [pytest.approx([p for _, p in plan], abs=2e-6) for plan in expected], decoder
