"""Encoding for the sequence models: (task, scene) features and plans as padded tensors.

A step of its own (nanoGPT's habit), shared by training, evaluation and the planner:

- `model_spec(domain)`: the tokens and feature sizes a sequence model is built for;
- `encode_features(domain, scene_encoder, tasks, scenes)`: f^I, f^T and the object tokens;
- `encode_plans(spec, plans)`: teacher-forcing inputs and targets, padded with IGNORE.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch

from ml.domain.aog import AtomicAction
from ml.domain.scene import image_feature_dim
from ml.encode.scenes import object_row_dim, task_one_hot

IGNORE = -100  # padding in target tensors


@dataclass(frozen=True)
class AtomicIndex:
    """The atomic-action id space of a vocabulary: (action token, object token) pairs + stop."""

    action_tokens: tuple[str, ...]
    object_tokens: tuple[str, ...]

    @classmethod
    def of(cls, vocabulary: Any) -> AtomicIndex:
        """The id space of a vocabulary's action and object tokens (task_fail included)."""
        return cls(tuple(vocabulary.action_tokens), tuple(vocabulary.object_tokens))

    @property
    def n_actions(self) -> int:
        return len(self.action_tokens)

    @property
    def n_objects(self) -> int:
        return len(self.object_tokens)

    @property
    def stop(self) -> int:
        """The stop column: one past the last atomic id."""
        return self.n_actions * self.n_objects

    def id_of(self, atomic: AtomicAction) -> int:
        try:
            a = self.action_tokens.index(atomic.action)
            o = self.object_tokens.index(atomic.object)
        except ValueError:
            raise ValueError(
                f"atomic action {atomic} is outside the vocabulary "
                f"(actions: {', '.join(self.action_tokens)}; "
                f"objects: {', '.join(self.object_tokens)})"
            ) from None
        return a * self.n_objects + o

    def ids(self, actions: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        """The atomic ids of (action token, object token) id tensors of one shape."""
        return actions * self.n_objects + objects

    def atomic(self, atomic_id: int) -> AtomicAction:
        a, o = divmod(atomic_id, self.n_objects)
        return AtomicAction(self.action_tokens[a], self.object_tokens[o])

    @functools.cached_property
    def table(self) -> tuple[AtomicAction, ...]:
        """Every atomic id's action, built once (Decoded.plans reads it for every batch)."""
        return tuple(self.atomic(i) for i in range(self.stop))


@dataclass(frozen=True)
class ModelSpec:
    """The vocabulary and feature sizes a sequence model was built for (stored in checkpoints)."""

    action_tokens: tuple[str, ...]
    object_tokens: tuple[str, ...]
    atomic_actions: tuple[str, ...]  # every leaf of every AOG, "action(object)"; the joint head
    image_dim: int
    task_dim: int
    object_dim: int = 0  # per-object token size ("ours"); 0 = no object tokens
    n_slots: int = 0  # object tokens + the agent
    row_dim: int = 0  # the scene row of one object (ml.encode.scenes.object_row_dim)
    max_plan_len: int = 0

    @functools.cached_property
    def index(self) -> AtomicIndex:
        """The atomic-id space of the tokens (built once: the decoders read it every step)."""
        return AtomicIndex(self.action_tokens, self.object_tokens)

    @property
    def n_actions(self) -> int:
        return self.index.n_actions

    @property
    def n_objects(self) -> int:
        return self.index.n_objects

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelSpec:
        known = {f.name for f in fields(cls)}
        return cls(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        )


def model_spec(domain: Any) -> ModelSpec:
    """The spec of a sequence model for `domain`: its tokens, AOG leaves and feature sizes."""
    vocab = domain.vocabulary
    leaves = sorted({str(a) for t in domain.tasks.values() for a in t.aog.leaves()})
    n_slots = len(vocab.object_tokens) + 1  # every object token, then the agent
    return ModelSpec(
        action_tokens=tuple(vocab.action_tokens),
        object_tokens=tuple(vocab.object_tokens),
        atomic_actions=tuple(leaves),
        image_dim=image_feature_dim(vocab),
        task_dim=domain.n_tasks,
        object_dim=object_row_dim(vocab) + 2 * n_slots,
        n_slots=n_slots,
        row_dim=object_row_dim(vocab),
        max_plan_len=max(len(p) for t in domain.tasks.values() for p in t.aog.parse_plans()),
    )


def encode_features(
    domain: Any, scene_encoder: Any, tasks: Sequence[str], scenes: Sequence[Any]
) -> dict[str, torch.Tensor]:
    """What every sequence model reads for a batch of (task, scene): image f^I (B, dim_I),
    task f^T (B, n_tasks), and for "ours" one token per object slot and the agent (B, K, d)
    with its mask (B, K), the scene rows alone (B, K, row_dim; the agent's is zeros) and the
    centre distances (B, K, K)."""
    scene = scene_encoder.encode(scenes)
    task_rows = torch.tensor(domain.task_rows(tasks), dtype=torch.long)
    numbers = torch.tensor([task.index for task in domain.tasks.values()])[task_rows]
    batch, n = scene.present.shape
    # Token k = object token k (a fixed slot per class), token n = the agent; each carries its
    # row of distances to every other token and a one-hot of which token it is.
    rows = torch.cat([scene.objects, scene.objects.new_zeros(batch, 1, scene.objects.shape[-1])], 1)
    identity = torch.eye(n + 1).expand(batch, n + 1, n + 1)
    mask = torch.cat([scene.present, scene.present.new_ones(batch, 1)], dim=1)
    return {
        "task_row": task_rows,  # what the graph tables are indexed by
        "image": scene.image,
        "task": task_one_hot(numbers, domain.n_tasks),
        "objects": torch.cat([rows, scene.distances, identity], dim=-1),
        "object_mask": mask,
        "rows": rows,
        "distances": scene.distances,
    }


def encode_plans(spec: ModelSpec, plans: Sequence[Sequence[Any]]) -> dict[str, torch.Tensor]:
    """Teacher-forcing tensors (N, L + 1), L = the longest plan: prev_action/prev_object (the
    start token, then the plan), targets action/object/atomic (the plan, then stop; IGNORE
    after), and lengths (N,) = plan length + 1 (the stop step)."""
    n_obj = spec.n_objects
    atomic_pos = {a: i for i, a in enumerate(spec.atomic_actions)}
    width = max((len(p) for p in plans), default=0) + 1
    shape = (len(plans), width)
    prev_a = torch.full(shape, spec.n_actions, dtype=torch.long)  # start token = n_actions
    prev_o = torch.full(shape, n_obj, dtype=torch.long)
    tgt_a = torch.full(shape, IGNORE, dtype=torch.long)
    tgt_o = torch.full(shape, IGNORE, dtype=torch.long)
    tgt_j = torch.full(shape, IGNORE, dtype=torch.long)
    lengths = torch.zeros(len(plans), dtype=torch.long)
    for i, plan in enumerate(plans):
        a_ids, o_ids, j_ids = [], [], []
        for step in plan:
            try:
                a_ids.append(spec.action_tokens.index(step.action))
                o_ids.append(spec.object_tokens.index(step.object))
            except ValueError:
                raise ValueError(f"plan step {step} is outside the model's vocabulary") from None
            # An atomic action no AOG has (possible in a hand-made plan) only the joint head
            # cannot learn: it is ignored there.
            j_ids.append(atomic_pos.get(str(step), IGNORE))
        k = len(plan)
        prev_a[i, 1 : k + 1] = torch.tensor(a_ids, dtype=torch.long)
        prev_o[i, 1 : k + 1] = torch.tensor(o_ids, dtype=torch.long)
        tgt_a[i, :k], tgt_o[i, :k], tgt_j[i, :k] = (
            torch.tensor(a_ids, dtype=torch.long),
            torch.tensor(o_ids, dtype=torch.long),
            torch.tensor(j_ids, dtype=torch.long),
        )
        tgt_a[i, k], tgt_o[i, k], tgt_j[i, k] = spec.n_actions, n_obj, len(spec.atomic_actions)
        lengths[i] = k + 1
    return {
        "prev_action": prev_a,
        "prev_object": prev_o,
        "action": tgt_a,
        "object": tgt_o,
        "atomic": tgt_j,
        "lengths": lengths,
    }
