"""Scenes (what a detector or an annotator says is in one image) and their features.

Schema and validation follow spec §2: at most one object per class, a normalized bbox
`[x, y, w, h]` inside the image, attributes defaulting to their first value, an agent
position defaulting to the bottom centre. Errors name the field and the allowed values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ml.domain.errors import SceneError
from ml.domain.vocabulary import Vocabulary

DEFAULT_AGENT = (0.5, 1.0)
# Boxes drawn to the image edge land a rounding error past it; that is not "outside".
EDGE_TOLERANCE = 1e-6


@dataclass(frozen=True)
class SceneObject:
    cls: str
    bbox: tuple[float, float, float, float]
    attributes: dict[str, str] = field(default_factory=dict, hash=False)

    @property
    def center(self) -> tuple[float, float]:
        x, y, w, h = self.bbox
        return (x + w / 2, y + h / 2)

    def to_dict(self) -> dict[str, Any]:
        return {"class": self.cls, "bbox": list(self.bbox), "attributes": dict(self.attributes)}


@dataclass(frozen=True)
class Scene:
    objects: tuple[SceneObject, ...]
    agent: tuple[float, float] = DEFAULT_AGENT

    def get(self, cls: str) -> SceneObject | None:
        for obj in self.objects:
            if obj.cls == cls:
                return obj
        return None

    def __contains__(self, cls: str) -> bool:
        return self.get(cls) is not None

    def to_dict(self) -> dict[str, Any]:
        return {
            "objects": [o.to_dict() for o in self.objects],
            "agent": {"x": self.agent[0], "y": self.agent[1]},
        }

    @classmethod
    def from_dict(cls, data: Any, vocabulary: Vocabulary) -> Scene:
        if not isinstance(data, dict):
            raise SceneError("scene", "a scene is an object with 'objects' (and 'agent')")
        unknown = sorted(set(data) - {"objects", "agent"})
        if unknown:
            raise SceneError(unknown[0], "unknown field; allowed: objects, agent")
        raw_objects = data.get("objects", [])
        if not isinstance(raw_objects, list):
            raise SceneError("objects", "must be a list")
        objects = []
        seen: dict[str, int] = {}
        for i, raw in enumerate(raw_objects):
            obj = _object_from_dict(raw, vocabulary, f"objects[{i}]")
            if obj.cls in seen:
                raise SceneError(
                    f"objects[{i}].class",
                    f"a second {obj.cls!r} (objects[{seen[obj.cls]}] is one); at most one "
                    "object per class",
                )
            seen[obj.cls] = i
            objects.append(obj)
        agent = DEFAULT_AGENT
        if data.get("agent") is not None:
            raw_agent = data["agent"]
            if not isinstance(raw_agent, dict) or set(raw_agent) - {"x", "y"}:
                raise SceneError("agent", "must be {x, y}, normalized to the image")
            x = _number(raw_agent.get("x", DEFAULT_AGENT[0]), "agent.x")
            y = _number(raw_agent.get("y", DEFAULT_AGENT[1]), "agent.y")
            for name, v in (("x", x), ("y", y)):
                if not 0.0 <= v <= 1.0:
                    raise SceneError(f"agent.{name}", f"{v} is outside the image (0..1)")
            agent = (x, y)
        return cls(tuple(objects), agent)


def _number(value: Any, path: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise SceneError(path, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise SceneError(path, f"must be a finite number, got {value!r}")
    return float(value)


_OBJECT_FIELDS = frozenset(("class", "bbox", "attributes"))


def _object_from_dict(raw: Any, vocabulary: Vocabulary, path: str) -> SceneObject:
    # Runs for every object of every request (POST /plan/batch: 10,000 a call), hence the
    # lookups prepared once per vocabulary and the plain loops.
    if not isinstance(raw, dict):
        raise SceneError(path, "an object is {class, bbox, attributes}")
    if not raw.keys() <= _OBJECT_FIELDS:
        unknown = sorted(set(raw) - _OBJECT_FIELDS)
        raise SceneError(f"{path}.{unknown[0]}", "unknown field; allowed: class, bbox, attributes")
    name = raw.get("class")
    specs = vocabulary.class_attributes.get(name) if isinstance(name, str) else None
    if specs is None:
        classes = vocabulary.class_names
        raise SceneError(
            f"{path}.class",
            f"unknown class {name!r}; allowed: {', '.join(classes)}",
            allowed=list(classes),
        )
    bbox = raw.get("bbox")
    if not isinstance(bbox, list | tuple) or len(bbox) != 4:
        raise SceneError(f"{path}.bbox", "must be [x, y, w, h], normalized to the image")
    coords = list(bbox)
    for i, v in enumerate(coords):
        if type(v) is not float or not math.isfinite(v):  # the common case checked cheaply
            coords[i] = _number(v, f"{path}.bbox[{i}]")
    x, y, w, h = coords
    if w <= 0 or h <= 0:
        raise SceneError(f"{path}.bbox", f"width and height must be > 0, got w={w}, h={h}")
    tol = EDGE_TOLERANCE
    if x < -tol or y < -tol or x + w > 1 + tol or y + h > 1 + tol:
        raise SceneError(
            f"{path}.bbox",
            f"[{x}, {y}, {w}, {h}] lies outside the image: need x, y >= 0, x + w <= 1, y + h <= 1",
        )
    raw_attrs = raw.get("attributes") or {}
    if not isinstance(raw_attrs, dict):
        raise SceneError(f"{path}.attributes", "must be an object of attribute: value")
    for key, value in raw_attrs.items():
        spec = specs.get(key)
        if spec is None:
            allowed = ", ".join(specs) if specs else "none"
            raise SceneError(
                f"{path}.attributes.{key}",
                f"{name} has no attribute {key!r}; allowed: {allowed}",
                allowed=list(specs),
            )
        if value not in spec.values:
            raise SceneError(
                f"{path}.attributes.{key}",
                f"unknown value {value!r} for {name}.{key}; allowed: {', '.join(spec.values)}",
                allowed=list(spec.values),
            )
    # Every attribute of the class, in its declared order; omitted ones take the default.
    attributes = {k: raw_attrs.get(k, spec.default) for k, spec in specs.items()}
    return SceneObject(name, (x, y, w, h), attributes)


def object_feature_dim(vocabulary: Vocabulary) -> int:
    groups = sum(len(values) for _, values in vocabulary.feature_groups)
    return len(vocabulary.classes) + groups + 4


def image_feature_dim(vocabulary: Vocabulary) -> int:
    # One slot per scene class: the maximum object count, since a class occurs at most once.
    return len(vocabulary.classes) * object_feature_dim(vocabulary) + 2


def object_features(obj: SceneObject, vocabulary: Vocabulary) -> np.ndarray:
    """One-hot class, one one-hot group per attribute key (zeros where absent), bbox."""
    out = np.zeros(object_feature_dim(vocabulary), dtype=np.float32)
    out[vocabulary.class_names.index(obj.cls)] = 1.0
    offset = len(vocabulary.classes)
    for key, values in vocabulary.feature_groups:
        if key in obj.attributes:
            out[offset + values.index(obj.attributes[key])] = 1.0
        offset += len(values)
    out[offset : offset + 4] = obj.bbox
    return out


def image_features(scene: Scene, vocabulary: Vocabulary) -> np.ndarray:
    """The paper's f^I: objects in canonical class order, zero-padded, then the agent x, y."""
    order = {c: i for i, c in enumerate(vocabulary.class_names)}
    dim = object_feature_dim(vocabulary)
    out = np.zeros(image_feature_dim(vocabulary), dtype=np.float32)
    for slot, obj in enumerate(sorted(scene.objects, key=lambda o: order[o.cls])):
        out[slot * dim : (slot + 1) * dim] = object_features(obj, vocabulary)
    out[-2:] = scene.agent
    return out
