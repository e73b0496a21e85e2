"""What every trainer shares: progress callbacks, cooperative cancellation, the optimiser,
the result type.

The service's jobs pass a `TrainCallbacks` to report progress (epoch, loss, validation
metrics) and to cancel cooperatively: trainers call `check_cancel(callbacks)` between epochs
(and, where epochs are long, between batches), which raises `TrainingCancelled`. Both
`ml.train.aog_lstm.train_aog_lstm` and `ml.train.action_lstm.train_action_lstm` use these.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import torch


@runtime_checkable
class TrainCallbacks(Protocol):
    """Progress reporting and cooperative cancellation for a training run."""

    def on_epoch(self, epoch: int, total: int, loss: float, metrics: dict) -> None: ...

    def should_stop(self) -> bool: ...


class TrainingCancelled(Exception):
    """Raised by a trainer when its callbacks asked it to stop."""

    def __init__(self, epoch: int) -> None:
        super().__init__(f"training cancelled at epoch {epoch}")
        self.epoch = epoch


@dataclass
class TrainResult:
    """A trained model, its metrics on the validation split, and the per-epoch history.

    `history` holds one dict per epoch (at least `epoch` and `loss`, plus the validation
    metrics that epoch was scored with); `metrics` are those of the selected model.
    """

    model: Any
    metrics: dict = field(default_factory=dict)
    history: list[dict] = field(default_factory=list)


def check_cancel(callbacks: TrainCallbacks | None, epoch: int) -> None:
    """Raise TrainingCancelled if the callbacks ask to stop."""
    if callbacks is not None and callbacks.should_stop():
        raise TrainingCancelled(epoch)


def report_epoch(
    callbacks: TrainCallbacks | None, epoch: int, total: int, loss: float, metrics: dict
) -> None:
    """Forward one epoch's progress to the callbacks, if any."""
    if callbacks is not None:
        callbacks.on_epoch(epoch, total, loss, metrics)


def make_optimizer(model: torch.nn.Module, config: Any) -> torch.optim.Optimizer:
    """The optimiser a training config names: "sgd" (with momentum) or "adam" (AdamW)."""
    if config.training.optimizer == "sgd":
        return torch.optim.SGD(
            model.parameters(),
            lr=config.training.lr,
            momentum=config.training.momentum,
            weight_decay=config.training.weight_decay,
        )
    return torch.optim.AdamW(
        model.parameters(), lr=config.training.lr, weight_decay=config.training.weight_decay
    )
