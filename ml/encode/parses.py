"""Annotated parses as the AOG-LSTMs' batches: scenes, task rows and parse states.

    codec = DomainCodec(domain)
    batch, targets = encode_batch(codec, tasks, scenes, choices)  # targets (B, T), IGNORE padded

A step of its own, shared by training, generation and evaluation. `DomainCodec` holds a
domain's encoders (scenes, graphs, parse states), shared by the members of an ensemble so
that states and scene rows are numbered and cached once.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ml.domain.domain import Domain
from ml.domain.scene import Scene
from ml.encode.graphs import GraphTables
from ml.encode.parse_states import ParseStates
from ml.encode.plans import IGNORE
from ml.encode.scenes import SceneEncoder, SceneTensors


@dataclass
class AOGBatch:
    """What the AOG-LSTM reads: scenes, tasks, and per sample its parse states in order."""

    scenes: SceneTensors
    rows: torch.Tensor  # (B,) task rows (GraphTables order)
    states: torch.Tensor  # (B, T) ParseStates ids; padded with the sample's first state
    mask: torch.Tensor  # (B, T) bool, real or-node steps

    def __len__(self) -> int:
        return self.rows.shape[0]

    def index(self, idx: torch.Tensor) -> AOGBatch:
        return AOGBatch(self.scenes.index(idx), self.rows[idx], self.states[idx], self.mask[idx])


class DomainCodec:
    """A domain's encoders (scenes, graphs, parse states), shared by the members of an ensemble
    so that states and scene rows are numbered and cached once."""

    def __init__(self, domain: Domain) -> None:
        self.domain = domain
        self.scenes = SceneEncoder(domain.vocabulary)
        self.tables = GraphTables(domain)
        self.states = ParseStates(self.tables)
        # Few states per task (a few hundred in all for the household graphs): number them
        # all up front, so that decoding is table lookups and tensors never grow mid-batch.
        self.states.expand_all()

    def task_rows(self, tasks: Sequence[str]) -> torch.Tensor:
        return torch.tensor(self.domain.task_rows(tasks), dtype=torch.long)


def encode_batch(
    codec: DomainCodec,
    tasks: Sequence[str],
    scenes: Sequence[Scene],
    choices: Sequence[Sequence[int]] | None = None,
    *,
    scene_encoder: SceneEncoder | None = None,
) -> tuple[AOGBatch, torch.Tensor | None]:
    """Encode samples once (a step of its own): the batch and, given choices, targets (B, T).

    Without choices the batch holds only each sample's first state (for decoding).
    `scene_encoder`: instead of the codec's (which caches every scene it encodes), e.g. a
    planner's, which never sees a scene twice.
    """
    rows = codec.task_rows(tasks)
    scene_tensors = (scene_encoder or codec.scenes).encode(scenes)
    if choices is None:
        first = [codec.states.state(int(r), ()) for r in rows.tolist()]
        states = torch.tensor(first, dtype=torch.long).unsqueeze(1)
        return AOGBatch(
            scene_tensors, rows, states, torch.ones_like(states, dtype=torch.bool)
        ), None
    for task, c in zip(tasks, choices, strict=True):
        codec.domain.task(task).aog.validate_choices(list(c))
    pairs = zip(rows.tolist(), choices, strict=True)
    seqs = [codec.states.sequence(int(r), list(c)) for r, c in pairs]
    width = max((len(s) for s in seqs), default=1)
    states = torch.zeros(len(seqs), width, dtype=torch.long)
    targets = torch.full((len(seqs), width), IGNORE, dtype=torch.long)
    for i, (seq, c) in enumerate(zip(seqs, choices, strict=True)):
        states[i, :] = seq[0]
        states[i, : len(seq)] = torch.tensor(seq)
        targets[i, : len(c)] = torch.tensor(list(c))
    return AOGBatch(scene_tensors, rows, states, targets != IGNORE), targets
