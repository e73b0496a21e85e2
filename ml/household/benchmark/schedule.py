"""The benchmark's two configurations and their schedules: what `aogplan bench` trains.

"paper" is the paper's models, SGD schedule and greedy decoding; "ours" our models, Adam and
constrained decoding. `FULL` is the recorded benchmark's schedule, `QUICK` the smoke test's
(a fifth of the pool, a quarter of test, a few epochs), `PAPER` the paper's own epoch counts
for its configuration (`aogplan bench --paper-schedule`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from ml.models.config import ActionLSTMConfig, AOGLSTMConfig
from ml.samples import AnnotatedSample, PlanSample

CONFIGS = ("paper", "ours")
LEARNING_CURVE = (50, 100, 215, 430, 860)


@dataclass(frozen=True)
class Schedule:
    aog_epochs: dict  # per configuration
    aog_aug_epochs: dict  # the AOG-LSTM on annotations + generated samples (13x the data)
    action_epochs: dict  # Action-LSTM on annotations + generated samples
    curriculum_k: dict  # tau += 0.2 every K epochs
    small_epochs: dict  # sequence models on the annotations alone (13x fewer samples)
    pool: int | None  # pool items used (None: all)
    curve_sizes: tuple[int, ...]
    curve_action_epochs: int
    test_limit: int | None = None  # score on the first n of test (round-robin over tasks)


# The paper trains for hundreds of epochs (tau grows every K = 100); on 2 CPU cores the full
# run has an hour, so the schedule is compressed: tau still goes 0.2 -> 0.8 (every sample in)
# within the first half of the epochs, and selection on val picks the best epoch. The paper's
# AOG-LSTM gets the 150 epochs its per-sample loss needs to fit the annotations (about 110).
FULL = Schedule(
    aog_epochs={"paper": 150, "ours": 150},
    aog_aug_epochs={"paper": 15, "ours": 30},
    action_epochs={"paper": 20, "ours": 30},
    curriculum_k={"paper": 3, "ours": 5},
    small_epochs={"paper": 100, "ours": 100},
    pool=None,
    curve_sizes=LEARNING_CURVE,
    curve_action_epochs=15,
)
QUICK = Schedule(
    aog_epochs={"paper": 20, "ours": 40},
    aog_aug_epochs={"paper": 2, "ours": 6},
    action_epochs={"paper": 3, "ours": 10},
    curriculum_k={"paper": 1, "ours": 2},
    small_epochs={"paper": 20, "ours": 20},
    pool=520,
    curve_sizes=(50, 215),
    curve_action_epochs=5,
    test_limit=240,
)
# The paper's own schedule for its configuration (§VI-A): tau from 0.2, + 0.2 after every
# K = 100 epochs, 300 epochs for the Action-LSTMs (ActionLSTMConfig.paper()) so that tau
# reaches 0.8; the paper gives no epoch count for the AOG-LSTM, which gets the same 300. Ours
# keeps FULL's schedule; no learning curve (five more pipelines at these epochs). About
# 1 h 45 min on an idle 2-core box (FULL's stage times scaled by the epochs).
PAPER = Schedule(
    aog_epochs={"paper": 300, "ours": 150},
    aog_aug_epochs={"paper": 300, "ours": 30},
    action_epochs={"paper": 300, "ours": 30},
    curriculum_k={"paper": 100, "ours": 5},
    small_epochs={"paper": 300, "ours": 100},
    pool=None,
    curve_sizes=(),
    curve_action_epochs=15,
)


def action_config(name: str, schedule: Schedule, **overrides: Any) -> ActionLSTMConfig:
    """The Action-LSTM of a configuration: `ActionLSTMConfig.paper()` or our defaults, on the
    schedule's epochs."""
    base: dict[str, Any] = dict(
        epochs=schedule.action_epochs[name], curriculum_k=schedule.curriculum_k[name]
    )
    if name == "paper":
        return ActionLSTMConfig.paper(**{**base, **overrides})
    return ActionLSTMConfig(**{**base, **overrides})


def aog_config(name: str, epochs: int) -> AOGLSTMConfig:
    return AOGLSTMConfig.paper(epochs=epochs) if name == "paper" else AOGLSTMConfig(epochs=epochs)


def kind_of(name: str, base: str) -> str:
    """The registry kind of a configuration's model: the paper's ("action_lstm") or ours
    ("action_lstm_ours")."""
    return base if name == "paper" else f"{base}_ours"


def decoder_of(name: str) -> str:
    return "greedy" if name == "paper" else "constrained"


def subset(samples: Sequence[Any], n: int) -> list[Any]:
    """The first n samples, taken round-robin over tasks (every task keeps its share)."""
    by_task: dict[str, list[Any]] = {}
    for s in samples:
        by_task.setdefault(s.task, []).append(s)
    out: list[Any] = []
    queues = list(by_task.values())
    while len(out) < n and any(queues):
        for q in queues:
            if q and len(out) < n:
                out.append(q.pop(0))
    return out


def to_annotated(domain: Any, samples: Sequence[PlanSample]) -> list[AnnotatedSample]:
    return [
        AnnotatedSample(s.task, s.scene, tuple(domain.tasks[s.task].aog.choices_for_plan(s.plan)))
        for s in samples
    ]
