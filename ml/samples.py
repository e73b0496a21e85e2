"""The sample types that flow between the method's stages.

Annotation (or-node choices) -> AOG-LSTM training; pool item -> generated sample (choices,
or-node distributions, uncertainty); plan sample -> Action-LSTM training and evaluation.
Kept free of torch so the service and the data tools can use them cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ml.domain.aog import AtomicAction
from ml.domain.scene import Scene


@dataclass(frozen=True)
class AnnotatedSample:
    """A scene, a task, and the or-node choices a person (or the oracle) made."""

    task: str
    scene: Scene
    choices: tuple[int, ...]
    sample_id: str = ""


@dataclass(frozen=True)
class PoolItem:
    """An unlabeled (scene, task) pair for the AOG-LSTM to label."""

    task: str
    scene: Scene
    sample_id: str = ""


@dataclass(frozen=True)
class GeneratedSample:
    """What the AOG-LSTM predicted for a pool item, with its uncertainty (mean entropy, nats)."""

    task: str
    scene: Scene
    choices: tuple[int, ...]
    distributions: tuple[tuple[float, ...], ...]  # one per visited or-node, over its branches
    plan: tuple[AtomicAction, ...]
    uncertainty: float
    sample_id: str = ""


@dataclass(frozen=True)
class PlanSample:
    """A scene, a task and its atomic-action sequence: what the Action-LSTM learns from.

    `uncertainty` is None for annotated samples (always in the curriculum) and the
    generated sample's uncertainty otherwise; `next_actions`, where set, are soft targets
    the Action-LSTM is trained towards beside the plan (ActionLSTMConfig.distill).
    """

    task: str
    scene: Scene
    plan: tuple[AtomicAction, ...]
    uncertainty: float | None = None
    sample_id: str = ""
    meta: dict = field(default_factory=dict, compare=False, hash=False)
    # The teacher's distribution over the next atomic action at every step (ml.distill):
    # per step, (atomic action text, probability) pairs, "" for stop; None: the plan alone.
    next_actions: tuple[tuple[tuple[str, float], ...], ...] | None = field(
        default=None, compare=False, hash=False
    )
