"""Scenes as tensors: the paper's image features f^I, one row per object token, distances.

`SceneEncoder.encode(scenes) -> SceneTensors`: f^I, plus an object-centric view of the same
scene (one row per object token: present, attribute one-hots, bbox, centre) and the
distances between object centres and the agent's initial position. Rows are cached per
scene, so a scene seen in several tasks is encoded once. `task_one_hot` is the paper's f^T.
Generic: it reads the vocabulary and the scene, never a domain's rules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import torch

from ml.domain.scene import Scene, image_feature_dim, image_features
from ml.domain.vocabulary import Vocabulary


@dataclass
class SceneTensors:
    """A batch of encoded scenes. `n` = number of object tokens; index `n` is the agent."""

    image: torch.Tensor  # (B, dim_I) the paper's f^I
    objects: torch.Tensor  # (B, n, object_dim) present, attribute one-hots, bbox, centre
    present: torch.Tensor  # (B, n) bool
    positions: torch.Tensor  # (B, n + 1, 2) object centres, then the agent's initial position
    distances: torch.Tensor  # (B, n + 1, n + 1) between centres; 0 where an object is absent

    def __len__(self) -> int:
        return self.image.shape[0]

    def index(self, idx: torch.Tensor | slice) -> SceneTensors:
        return SceneTensors(*(getattr(self, f.name)[idx] for f in fields(self)))

    def to(self, device: torch.device | str) -> SceneTensors:
        return SceneTensors(*(getattr(self, f.name).to(device) for f in fields(self)))


def object_row_dim(vocabulary: Vocabulary) -> int:
    """present (1) + one one-hot group per attribute key + bbox (4) + centre (2)."""
    return 1 + sum(len(values) for _, values in vocabulary.feature_groups) + 4 + 2


class SceneEncoder:
    """Encodes scenes into `SceneTensors`, caching each scene's rows (scenes are immutable)."""

    def __init__(self, vocabulary: Vocabulary, cache_size: int = 200_000) -> None:
        self.vocabulary = vocabulary
        self.object_index = {o: i for i, o in enumerate(vocabulary.object_tokens)}
        self.n_objects = len(vocabulary.object_tokens)
        self.object_dim = object_row_dim(vocabulary)
        self.image_dim = image_feature_dim(vocabulary)
        self.cache_size = cache_size
        self._cache: dict[Scene, tuple[np.ndarray, ...]] = {}

    def _rows(self, scene: Scene) -> tuple[np.ndarray, ...]:
        hit = self._cache.get(scene)
        if hit is not None:
            return hit
        objects = np.zeros((self.n_objects, self.object_dim), dtype=np.float32)
        positions = np.zeros((self.n_objects + 1, 2), dtype=np.float32)
        for obj in scene.objects:
            # One object per class in a scene (spec §2), so the object token is its slot.
            i = self.object_index[obj.cls]
            row = objects[i]
            row[0] = 1.0
            offset = 1
            for key, values in self.vocabulary.feature_groups:
                if key in obj.attributes:
                    row[offset + values.index(obj.attributes[key])] = 1.0
                offset += len(values)
            row[offset : offset + 4] = obj.bbox
            row[offset + 4 : offset + 6] = obj.center
            positions[i] = obj.center
        positions[-1] = scene.agent
        present = np.zeros(self.n_objects + 1, dtype=bool)
        present[:-1] = objects[:, 0] > 0
        present[-1] = True
        diff = positions[:, None, :] - positions[None, :, :]
        distances = np.sqrt((diff**2).sum(-1)).astype(np.float32)
        distances *= present[:, None] & present[None, :]
        rows = (image_features(scene, self.vocabulary), objects, present[:-1], positions, distances)
        if len(self._cache) >= self.cache_size:
            self._cache.clear()  # a crude bound; hits within one pass are what matter
        self._cache[scene] = rows
        return rows

    def encode(self, scenes: Sequence[Scene]) -> SceneTensors:
        rows = [self._rows(s) for s in scenes]
        if not rows:
            n = self.n_objects
            return SceneTensors(
                torch.zeros(0, self.image_dim),
                torch.zeros(0, n, self.object_dim),
                torch.zeros(0, n, dtype=torch.bool),
                torch.zeros(0, n + 1, 2),
                torch.zeros(0, n + 1, n + 1),
            )
        stacked = [np.stack(parts) for parts in zip(*rows, strict=True)]
        return SceneTensors(*(torch.from_numpy(a) for a in stacked))


def task_one_hot(indices: torch.Tensor, n_tasks: int) -> torch.Tensor:
    """The paper's f^T from 1-based task numbers: (B,) -> (B, n_tasks)."""
    return torch.nn.functional.one_hot(indices - 1, n_tasks).float()


def branch_distances(
    scenes: SceneTensors, first_object: torch.Tensor, last_object: torch.Tensor
) -> torch.Tensor:
    """Distance from each branch's first-leaf object to where the plan so far has been.

    first_object: (B, n_b) object tokens (n = the agent column); last_object: (B, n_a)
    per primitive action the object of its most recent leaf (or the agent column).
    Returns (B, n_b, n_a + 1): one distance per action slot, then to the agent's start.
    """
    batch, n_b = first_object.shape
    n_cols = scenes.distances.shape[-1]
    agent = torch.full((batch, 1), n_cols - 1, dtype=last_object.dtype)
    targets = torch.cat([last_object, agent], dim=1)  # (B, n_a + 1)
    rows = scenes.distances.gather(1, first_object.unsqueeze(-1).expand(batch, n_b, n_cols))
    return rows.gather(2, targets.unsqueeze(1).expand(batch, n_b, targets.shape[1]))
