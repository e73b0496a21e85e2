"""Shared pieces of the Action-LSTM tests: the household domain, small seeded splits, tiny
configs that train in seconds."""

from __future__ import annotations

import functools

from ml.household import load_household
from ml.household.dataset import build_samples
from ml.models import kinds_of
from ml.models.config import ActionLSTMConfig
from ml.samples import PlanSample

# Every sequence model kind.
MODEL_CASES = kinds_of("action_lstm")


def domain():  # type: ignore[no-untyped-def]
    return load_household()


@functools.cache
def splits(seed: int = 0) -> dict[str, list[PlanSample]]:
    built = build_samples(seed, splits=("train", "val", "test_unseen"))
    return {name: [s.plan_sample() for s in rows] for name, rows in built.items()}


def tiny_config(**overrides) -> ActionLSTMConfig:  # type: ignore[no-untyped-def]
    base = dict(
        hidden=32,
        feature_hidden=16,
        object_hidden=16,
        embed_dim=8,
        scorer_hidden=16,
        epochs=2,
        batch_size=16,
        optimizer="adam",
        lr=3e-3,
        weight_decay=0.0,
        curriculum_k=1,
        eval_every=1,
    )
    return ActionLSTMConfig(**{**base, **overrides})
