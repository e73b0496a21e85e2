"""The vocabulary of a domain: primitive actions, objects, scene classes and their attributes."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any

from ml.domain.errors import DomainError

TASK_FAIL = "task_fail"


@dataclass(frozen=True)
class AttributeSpec:
    """One attribute of a scene class; its default is the first value."""

    name: str
    values: tuple[str, ...]

    @property
    def default(self) -> str:
        return self.values[0]


# The derived tuples are cached_property: scene encoding reads them per object, and rebuilding
# them each time was most of the cost of encoding a scene. A frozen dataclass still
# has a __dict__, which is where cached_property stores them; eq and hash use the fields only.
@dataclass(frozen=True)
class Vocabulary:
    actions: tuple[str, ...]
    objects: tuple[str, ...]
    # Scene classes in canonical order (the order of image features) -> their attributes.
    classes: tuple[tuple[str, tuple[AttributeSpec, ...]], ...]

    @cached_property
    def class_names(self) -> tuple[str, ...]:
        return tuple(name for name, _ in self.classes)

    @cached_property
    def class_attributes(self) -> dict[str, dict[str, AttributeSpec]]:
        """Class -> its attributes by name, in declaration order (scene validation's lookup)."""
        return {name: {spec.name: spec for spec in attrs} for name, attrs in self.classes}

    def attributes_of(self, class_name: str) -> tuple[AttributeSpec, ...]:
        for name, attrs in self.classes:
            if name == class_name:
                return attrs
        raise KeyError(class_name)

    @cached_property
    def feature_groups(self) -> tuple[tuple[str, tuple[str, ...]], ...]:
        """Attribute key -> every value it takes in any class, in first-seen order.

        One one-hot group per key in the image features (content: empty/water/tea/clothes...).
        """
        groups: dict[str, list[str]] = {}
        for _, attrs in self.classes:
            for spec in attrs:
                values = groups.setdefault(spec.name, [])
                values.extend(v for v in spec.values if v not in values)
        return tuple((k, tuple(v)) for k, v in groups.items())

    @cached_property
    def state_dim(self) -> int:
        """The leading columns of an object's scene row that are its state: the present flag
        and every attribute one-hot (its box and centre follow)."""
        return 1 + sum(len(v) for _, v in self.feature_groups)

    @cached_property
    def action_tokens(self) -> tuple[str, ...]:
        """What a model predicts as the primitive action: the actions plus task_fail."""
        return self.actions + (TASK_FAIL,)

    @cached_property
    def object_tokens(self) -> tuple[str, ...]:
        return self.objects + (TASK_FAIL,)

    def to_dict(self) -> dict[str, Any]:
        return {
            "actions": list(self.actions),
            "objects": list(self.objects),
            "classes": {
                name: {spec.name: list(spec.values) for spec in attrs}
                for name, attrs in self.classes
            },
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], *, file: str = "") -> Vocabulary:
        for key in ("actions", "objects", "classes"):
            if key not in data:
                raise DomainError(f"missing key {key!r}", file=file, path="vocabulary")
        actions = tuple(data["actions"])
        objects = tuple(data["objects"])
        for kind, names in (("action", actions), ("object", objects)):
            seen: set[str] = set()
            for name in names:
                if not isinstance(name, str) or not name:
                    raise DomainError(f"{kind} names must be strings, got {name!r}", file=file)
                if name in seen:
                    raise DomainError(f"duplicate {kind} {name!r}", file=file, path=f"{kind}s")
                if name == TASK_FAIL:
                    raise DomainError(f"{TASK_FAIL!r} is reserved", file=file, path=f"{kind}s")
                seen.add(name)
        classes = []
        for name, attrs in data["classes"].items():
            if name not in objects:
                raise DomainError(
                    f"scene class {name!r} is not an object; objects: {', '.join(objects)}",
                    file=file,
                    path=f"classes.{name}",
                )
            specs = []
            for attr, values in (attrs or {}).items():
                if not values or len(set(values)) != len(values):
                    raise DomainError(
                        "an attribute needs distinct values (the default first)",
                        file=file,
                        path=f"classes.{name}.{attr}",
                    )
                specs.append(AttributeSpec(attr, tuple(values)))
            classes.append((name, tuple(specs)))
        return cls(actions, objects, tuple(classes))
