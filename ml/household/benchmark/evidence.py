"""What `aogplan bench` records beside the scores: how the generated labels compare with the
oracle's, their uncertainty, and an AOG-LSTM's training evidence."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ml.household import load_household
from ml.household.oracle import annotate
from ml.models.config import AOGLSTMConfig
from ml.samples import AnnotatedSample
from ml.train.aog_lstm import aog_metrics


def aog_training_record(
    result: Any, config: AOGLSTMConfig, kind: str, annotated: Sequence[AnnotatedSample]
) -> dict[str, Any]:
    """An AOG-LSTM's training evidence: per epoch the or-node accuracy on train and val
    (overall and per or-node label, in `history`), the epoch val chose, and the chosen
    model's accuracies on its own training set."""
    on_train = aog_metrics(result.model, annotated)
    return {
        "kind": kind,
        "config": config.to_dict(),
        "selected": {k: v for k, v in result.metrics.items() if not isinstance(v, dict)},
        "val_per_or_node": result.metrics.get("per_or_node", {}),
        "train": {
            "or_node_accuracy": on_train["or_node_accuracy"],
            "sequence_accuracy": on_train["sequence_accuracy"],
            "loss": on_train["loss"],
            "per_or_node": on_train["per_or_node"],
            "per_or_node_count": on_train["per_or_node_count"],
        },
        "history": result.history,
    }


def label_accuracy(domain: Any, generated: Sequence[Any]) -> float | None:
    """How many generated plans equal the oracle's (household only; a diagnostic the method
    never sees)."""
    if domain.hash() != load_household().hash() or not generated:
        return None
    right = sum(
        tuple(annotate(domain.tasks[g.task], g.scene).plan) == tuple(g.plan) for g in generated
    )
    return right / len(generated)


def quantiles(values: Sequence[float]) -> dict[str, float]:
    ordered = sorted(values)
    if not ordered:
        return {}
    return {
        f"q{q}": ordered[min(len(ordered) - 1, int(q / 100 * len(ordered)))]
        for q in (10, 25, 50, 75, 90)
    }
