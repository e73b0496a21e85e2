"""Scenes as tensors: the paper's image features f^I, one row per object token, distances.

`SceneEncoder.encode(scenes) -> SceneTensors`: f^I, plus an object-centric view of the same
scene (one row per object token: present, attribute one-hots, bbox, centre) and the
distances between object centres and the agent's initial position. Rows are cached per
scene, so a scene seen in several tasks is encoded once. `task_one_hot` is the paper's f^T.
Generic: it reads the vocabulary and the scene, never a domain's rules.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import torch

from ml.domain.scene import Scene, image_feature_dim, object_feature_dim
from ml.domain.vocabulary import Vocabulary


@dataclass(frozen=True, slots=True)
class SceneRows:
    """One scene as `SceneEncoder` writes it: per object in canonical class order, (class
    rank, object slot, bbox `(x, y, w, h)`, the attribute value columns it sets), and the
    agent's position. `SceneEncoder.rows(scene)` makes them of a Scene;
    `ml.encode.scene_json.SceneReader` of a scene as a client sent it, without a Scene.
    The columns mean something only to an encoder of the same vocabulary, which it names."""

    placed: tuple[tuple[int, int, tuple[float, float, float, float], tuple[int, ...]], ...]
    agent: tuple[float, float]
    vocabulary: Vocabulary = field(compare=False, repr=False)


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
    """Encodes scenes into `SceneTensors`, caching each scene's rows (scenes are immutable).

    A batch is encoded in one pass: the Python loop only collects, per object, which columns
    it sets (its slot, its class, its attribute values) and its box; numpy writes them all at
    once. `cache_size=0` skips the cache (a service sees each scene once: hashing it would
    only cost).
    """

    def __init__(self, vocabulary: Vocabulary, cache_size: int = 200_000) -> None:
        self.vocabulary = vocabulary
        self.object_index = {o: i for i, o in enumerate(vocabulary.object_tokens)}
        self.n_objects = len(vocabulary.object_tokens)
        self.object_dim = object_row_dim(vocabulary)
        self.image_dim = image_feature_dim(vocabulary)
        self.cache_size = cache_size
        self._cache: dict[Scene, tuple[np.ndarray, ...]] = {}
        # Per class: its object slot, its image one-hot column; per (key, value): the column of
        # the value within the attribute groups (the same offset in both layouts).
        self._class_rank = {c: i for i, c in enumerate(vocabulary.class_names)}
        self.value_columns: dict[tuple[str, str], int] = {}
        offset = 0
        for key, values in vocabulary.feature_groups:
            for j, value in enumerate(values):
                self.value_columns[(key, value)] = offset + j
            offset += len(values)
        self._groups = offset
        self.group_keys = tuple(key for key, _ in vocabulary.feature_groups)
        # Per class (rank, object slot); the columns of a box and a centre in an object row,
        # and of a box within an object's block of f^I.
        self.slot_rank = {c: (r, self.object_index[c]) for c, r in self._class_rank.items()}
        self._n_classes = len(self._class_rank)
        self._block = object_feature_dim(vocabulary)
        self._box_columns = 1 + offset + np.arange(4)
        self._centre_columns = 5 + offset + np.arange(2)
        self._image_box_columns = self._n_classes + offset + np.arange(4)

    def encode(self, scenes: Sequence[Scene | SceneRows]) -> SceneTensors:
        if not scenes:
            n = self.n_objects
            return SceneTensors(
                torch.zeros(0, self.image_dim),
                torch.zeros(0, n, self.object_dim),
                torch.zeros(0, n, dtype=torch.bool),
                torch.zeros(0, n + 1, 2),
                torch.zeros(0, n + 1, n + 1),
            )
        if self.cache_size <= 0:
            return SceneTensors(*(torch.from_numpy(a) for a in self._encode_batch(scenes)))
        rows: list[tuple[np.ndarray, ...] | None] = [self._cache.get(s) for s in scenes]
        missing = list({s: None for s, r in zip(scenes, rows, strict=True) if r is None})
        if missing:
            if len(self._cache) + len(missing) > self.cache_size:
                self._cache.clear()  # a crude bound; hits within one pass are what matter
            fresh = self._encode_batch(missing)
            for i, scene in enumerate(missing):
                self._cache[scene] = tuple(part[i] for part in fresh)
            rows = [self._cache[s] if r is None else r for s, r in zip(scenes, rows, strict=True)]
        stacked = [np.stack(parts) for parts in zip(*rows, strict=True)]
        return SceneTensors(*(torch.from_numpy(a) for a in stacked))

    def rows(self, scene: Scene) -> SceneRows:
        """What the encoder writes for `scene`: its objects in canonical class order (stable,
        as sorted() by class rank), each with its slot, box and attribute value columns."""
        value_column, group_keys = self.value_columns, self.group_keys
        objs = scene.objects
        placed = []
        for rank, slot, k in sorted([(*self.slot_rank[o.cls], k) for k, o in enumerate(objs)]):
            obj = objs[k]
            attributes = obj.attributes
            columns = tuple(
                value_column[(key, attributes[key])] for key in group_keys if key in attributes
            )
            placed.append((rank, slot, obj.bbox, columns))
        return SceneRows(tuple(placed), scene.agent, self.vocabulary)

    def _encode_batch(self, scenes: Sequence[Scene | SceneRows]) -> tuple[np.ndarray, ...]:
        """(image, objects, present, positions, distances) of `scenes`, as numpy arrays."""
        if len(scenes) == 1:
            return self._encode_one(scenes[0])
        batch, n = len(scenes), self.n_objects
        width, image_dim, block = self.object_dim, self.image_dim, self._block
        n_classes = self._n_classes
        # Per object, the Python loop only lists flat indices: where a 1 goes in the object
        # rows and in f^I, and where its box goes (numpy then writes them all at once).
        object_ones, image_ones, object_at, image_at, boxes = [], [], [], [], []
        slot_rank, value_column, group_keys = self.slot_rank, self.value_columns, self.group_keys
        for b, scene in enumerate(scenes):
            base, image_base = b * n * width, b * image_dim
            if isinstance(scene, SceneRows):
                self._check_vocabulary(scene)
                for position, (rank, slot, box, columns) in enumerate(scene.placed):
                    row = base + slot * width
                    start = image_base + position * block
                    object_ones.append(row)
                    image_ones.append(start + rank)
                    object_at.append(row)
                    image_at.append(start)
                    boxes.append(box)
                    for column in columns:
                        object_ones.append(row + 1 + column)
                        image_ones.append(start + n_classes + column)
                continue
            # `rows(scene)` written out: building the rows first costs a quarter more.
            objs = scene.objects
            placed = sorted([(*slot_rank[o.cls], k) for k, o in enumerate(objs)])
            for position, (rank, slot, k) in enumerate(placed):
                obj = objs[k]
                # One object per class in a scene (spec §2), so the object token is its slot.
                row = base + slot * width
                start = image_base + position * block
                object_ones.append(row)
                image_ones.append(start + rank)
                object_at.append(row)
                image_at.append(start)
                boxes.append(obj.bbox)
                attributes = obj.attributes
                for key in group_keys:
                    if key in attributes:
                        column = value_column[(key, attributes[key])]
                        object_ones.append(row + 1 + column)
                        image_ones.append(start + n_classes + column)
        objects = np.zeros(batch * n * width, dtype=np.float32)
        image = np.zeros((batch, image_dim), dtype=np.float32)
        positions = np.zeros((batch, n + 1, 2), dtype=np.float32)
        box = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        # The centre in double precision, as SceneObject.center computes it, then stored.
        centre = box[:, :2] + box[:, 2:] / 2
        object_rows = np.asarray(object_at, dtype=np.int64)[:, None]
        objects[object_rows + self._box_columns] = box
        objects[object_rows + self._centre_columns] = centre
        objects[object_ones] = 1.0
        flat_image = image.reshape(-1)
        flat_image[np.asarray(image_at, dtype=np.int64)[:, None] + self._image_box_columns] = box
        flat_image[image_ones] = 1.0
        agents = np.asarray([scene.agent for scene in scenes], dtype=np.float64)
        image[:, -2:] = agents
        slots = object_rows[:, 0] // width  # b * n + i
        positions.reshape(-1, 2)[slots + slots // n] = centre  # row b * (n + 1) + i
        positions[:, -1] = agents
        return self._with_distances(image, objects.reshape(batch, n, width), positions)

    def _encode_one(self, scene: Scene | SceneRows) -> tuple[np.ndarray, ...]:
        """`_encode_batch` of one scene, written into Python lists and converted once (at
        one scene, numpy's per-call cost is most of the batch path's): the same values."""
        n, width, block = self.n_objects, self.object_dim, self._block
        groups, n_classes = self._groups, self._n_classes
        objects = [0.0] * (n * width)
        image = [0.0] * self.image_dim
        positions = [0.0] * (2 * (n + 1))
        rows = scene if isinstance(scene, SceneRows) else self.rows(scene)
        self._check_vocabulary(rows)
        for position, (rank, i, box, columns) in enumerate(rows.placed):
            row, start = i * width, position * block
            x, y, w, h = box
            centre = [x + w / 2, y + h / 2]  # in double precision, as SceneObject.center
            objects[row] = 1.0
            objects[row + 1 + groups : row + 5 + groups] = box
            objects[row + 5 + groups : row + 7 + groups] = centre
            image[start + rank] = 1.0
            image[start + n_classes + groups : start + n_classes + groups + 4] = box
            for column in columns:
                objects[row + 1 + column] = 1.0
                image[start + n_classes + column] = 1.0
            positions[2 * i : 2 * i + 2] = centre
        image[-2:] = positions[-2:] = rows.agent
        return self._with_distances(
            np.array(image, dtype=np.float32).reshape(1, -1),
            np.array(objects, dtype=np.float32).reshape(1, n, width),
            np.array(positions, dtype=np.float32).reshape(1, n + 1, 2),
        )

    def _check_vocabulary(self, rows: SceneRows) -> None:
        if rows.vocabulary is not self.vocabulary and rows.vocabulary != self.vocabulary:
            raise ValueError("scene rows read for another vocabulary than the encoder's")

    @staticmethod
    def _with_distances(
        image: np.ndarray, objects: np.ndarray, positions: np.ndarray
    ) -> tuple[np.ndarray, ...]:
        """(image, objects, present, positions, distances): the presence flags and the
        distances between centres (0 where an object is absent) added."""
        batch, n = objects.shape[:2]
        present = np.ones((batch, n + 1), dtype=bool)
        present[:, :-1] = objects[:, :, 0] > 0
        # x and y apart: numpy is slow over a last axis of length 2 (two thirds of encoding a
        # batch went there); dx * dx + dy * dy is the same float32 sum, to the bit.
        x, y = positions[..., 0], positions[..., 1]
        dx = x[:, :, None] - x[:, None, :]
        dy = y[:, :, None] - y[:, None, :]
        distances = np.sqrt(dx * dx + dy * dy, dtype=np.float32)
        distances *= present[:, :, None] & present[:, None, :]
        return image, objects, present[:, :-1].copy(), positions, distances


def task_one_hot(indices: torch.Tensor, n_tasks: int) -> torch.Tensor:
    """The paper's f^T from 1-based task numbers: (B,) -> (B, n_tasks)."""
    return torch.nn.functional.one_hot(indices - 1, n_tasks).float()


def branch_distances(
    distances: torch.Tensor, first_object: torch.Tensor, last_object: torch.Tensor
) -> torch.Tensor:
    """Distance from each branch's first-leaf object to where the plan so far has been.

    distances: (B, n + 1, n + 1) a batch's `SceneTensors.distances`; first_object: (B, n_b)
    object tokens (n = the agent column); last_object: (B, n_a) per primitive action the
    object of its most recent leaf (or the agent column).
    Returns (B, n_b, n_a + 1): one distance per action slot, then to the agent's start.
    """
    batch, n_b = first_object.shape
    n_cols = distances.shape[-1]
    agent = torch.full((batch, 1), n_cols - 1, dtype=last_object.dtype)
    targets = torch.cat([last_object, agent], dim=1)  # (B, n_a + 1)
    rows = distances.gather(1, first_object.unsqueeze(-1).expand(batch, n_b, n_cols))
    return rows.gather(2, targets.unsqueeze(1).expand(batch, n_b, targets.shape[1]))
