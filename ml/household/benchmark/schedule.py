"""The benchmark's two configurations and their schedules: what `aogplan bench` trains.

"paper" is the paper's models, SGD schedule and greedy decoding; "ours" our models, Adam and
constrained decoding. `FULL` is the recorded benchmark's schedule, `QUICK` the smoke test's
(a fifth of the pool, a quarter of test, a few epochs), `PAPER` the paper's own epoch counts
for its configuration (`aogplan bench --paper-schedule`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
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


# The per-configuration epoch counts of a schedule, in this order.
PER_CONFIG = ("aog_epochs", "aog_aug_epochs", "action_epochs", "curriculum_k", "small_epochs")


def make_schedule(paper: tuple[int, ...], ours: tuple[int, ...], **rest: Any) -> Schedule:
    """A Schedule from each configuration's epoch counts, in the order of PER_CONFIG."""
    per = {f: {"paper": p, "ours": o} for f, p, o in zip(PER_CONFIG, paper, ours, strict=True)}
    return Schedule(**per, **rest)


# The paper trains for hundreds of epochs (tau grows every K = 100); on 2 CPU cores the full
# run has an hour, so the schedule is compressed: tau still goes 0.2 -> 0.8 (every sample in)
# within the first half of the epochs, and selection on val picks the best epoch. The paper's
# AOG-LSTM gets the 150 epochs its per-sample loss needs to fit the annotations (about 110).
# (AOG-LSTM, AOG-LSTM w/ aug, Action-LSTM, K, sequence models on the annotations alone)
FULL = make_schedule(
    (150, 15, 20, 3, 100),
    (150, 30, 30, 5, 100),
    pool=None,
    curve_sizes=LEARNING_CURVE,
    curve_action_epochs=15,
)
QUICK = make_schedule(
    (20, 2, 3, 1, 20),
    (40, 6, 10, 2, 20),
    pool=520,
    curve_sizes=(50, 215),
    curve_action_epochs=5,
    test_limit=240,
)


def paper_only(base: Schedule, **paper: Any) -> Schedule:
    """`base` with the paper configuration's entries of the per-configuration fields
    replaced (ours keeps its own), and the others given as they are."""
    per = {f: {**getattr(base, f), "paper": v} for f, v in paper.items() if f in PER_CONFIG}
    rest = {f: v for f, v in paper.items() if f not in PER_CONFIG}
    return replace(base, **per, **rest)


# The paper's own schedule for its configuration (§VI-A): tau from 0.2, + 0.2 after every
# K = 100 epochs, 300 epochs for the Action-LSTMs (ActionLSTMConfig.paper()) so that tau
# reaches 0.8; the paper gives no epoch count for the AOG-LSTM, which gets the same 300. Ours
# keeps FULL's schedule; no learning curve (five more pipelines at these epochs). The paper
# configuration alone: 2 h 2 min on the shared 2-core box (docs/benchmark.md).
PAPER = paper_only(
    FULL,
    aog_epochs=300,
    aog_aug_epochs=300,
    action_epochs=300,
    curriculum_k=100,
    small_epochs=300,
    curve_sizes=(),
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
