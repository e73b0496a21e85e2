"""Seeded synthetic scenes for the household tasks, labeled by the oracle (spec §5, §6).

A scene for a task holds the objects the task needs, laid out along the task's route (the
objects its Reach or-nodes visit, in order) so that each Reach goes either way, random
attributes that make each optional step go either way, some distractors, and an agent that
starts at the default position or elsewhere. An infeasible scene is the same with one
requirement broken (an object missing or unusable). Scenes whose oracle margin is below
MIN_MARGIN are drawn again. Every draw comes from the `numpy.random.Generator` passed in,
so a seed fixes the scene.

    from ml.household.generator import generate
    scene, label = generate(load_household().task("make_tea"), np.random.default_rng(0))
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ml.domain.domain import Task
from ml.domain.scene import DEFAULT_AGENT, Scene
from ml.domain.vocabulary import Vocabulary
from ml.household import load_household
from ml.household.oracle import MIN_MARGIN, OracleLabel, annotate
from ml.household.simulator import R

EITHER = "either_source"  # a route stop where AddWater/AddHotWater picks dispenser or pot
SOURCES = ("water_dispenser", "pot")

# The objects each task's Reach or-nodes visit, in parse order (spec §4).
ROUTES: dict[str, tuple[str, ...]] = {
    "pour_cup_into_bowl": ("cup", "bowl"),
    "make_tea": ("cup", "tea_box", EITHER),
    "make_tea_dispenser": ("cup", "tea_box", "water_dispenser"),
    "make_tea_pot": ("cup", "tea_box", "pot"),
    "clean_board": ("eraser", "board"),
    "get_hot_water": ("cup", EITHER),
    "get_hot_water_pot": ("cup", "pot"),
    "get_hot_water_dispenser": ("cup", "water_dispenser"),
    "pour_water": ("cup", EITHER),
    "pour_water_pot": ("cup", "pot"),
    "pour_water_dispenser": ("cup", "water_dispenser"),
    "pour_tea_teapot": ("cup", "teapot"),
    "wash_clothes_machine": ("clothes", "washing_machine"),
    "wash_clothes_in_machine": ("washing_machine",),
    "put_clothes_closet": ("clothes", "closet"),
}

# What makes a route object usable for the task (spec §5); anything else is drawn at random.
_USABLE = {
    "tea_box": {"content": "tea"},
    "water_dispenser": {"content": "water"},
    "pot": {"content": "water"},
    "teapot": {"content": "tea"},
    "bowl": {"content": "empty"},
}
_TASK_USABLE = {
    "pour_cup_into_bowl": {"cup": {"content": "water"}},
    "wash_clothes_in_machine": {"washing_machine": {"content": "clothes"}},
}
# The value that makes a usable object unusable, per object (its usability attribute flipped).
_UNUSABLE = {
    "tea_box": {"content": "empty"},
    "water_dispenser": {"content": "empty"},
    "pot": {"content": "empty"},
    "teapot": {"content": "empty"},
    "bowl": {"content": "water"},
    "cup": {"content": "empty"},
    "washing_machine": {"content": "empty"},
}

# Box sizes (w, h ranges, normalized) per class: roughly how big each thing looks in a room.
BOX_SIZES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "cup": ((0.05, 0.07), (0.07, 0.10)),
    "pot": ((0.10, 0.14), (0.09, 0.12)),
    "water_dispenser": ((0.08, 0.11), (0.18, 0.26)),
    "tea_box": ((0.06, 0.09), (0.06, 0.08)),
    "bowl": ((0.08, 0.11), (0.05, 0.07)),
    "eraser": ((0.05, 0.07), (0.03, 0.04)),
    "board": ((0.20, 0.28), (0.14, 0.20)),
    "washing_machine": ((0.15, 0.20), (0.20, 0.27)),
    "teapot": ((0.08, 0.11), (0.08, 0.10)),
    "clothes": ((0.09, 0.12), (0.06, 0.09)),
    "closet": ((0.16, 0.22), (0.28, 0.38)),
}


@dataclass(frozen=True)
class GeneratorConfig:
    """The generator's probabilities, tuned so that the splits meet spec §6's balance."""

    p_near: float = 0.45  # a route object starts within R of where the agent is then
    p_default_agent: float = 0.3  # the agent starts at the default (bottom center)
    p_distractor: float = 0.35  # each class the task does not need appears anyway
    p_other_source_usable: float = 0.45  # AddWater: the farther source also holds water
    p_other_source_absent: float = 0.3  # ... or is not in the scene at all
    buffer: float = 0.03  # placement keeps distances this far from R (above MIN_MARGIN)
    max_tries: int = 200
    # Where a non-default agent starts, and a factor on every class's box size: the
    # benchmark's shifted test set (dataset.shifted_test) moves these, not the rules.
    agent_x: tuple[float, float] = (0.05, 0.95)
    agent_y: tuple[float, float] = (0.05, 1.0)
    box_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("p_near", "p_default_agent", "p_distractor", "p_other_source_usable"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"GeneratorConfig.{name} must be in [0, 1], got {value}")
        if self.p_other_source_usable + self.p_other_source_absent > 1.0:
            raise ValueError("GeneratorConfig: p_other_source_usable + _absent must be <= 1")
        if self.buffer < MIN_MARGIN:
            raise ValueError(f"GeneratorConfig.buffer must be >= MIN_MARGIN = {MIN_MARGIN}")
        for name in ("agent_x", "agent_y"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo <= hi <= 1.0:
                raise ValueError(f"GeneratorConfig.{name} must be 0 <= lo <= hi <= 1, got {lo, hi}")
        if not 0.25 <= self.box_scale <= 2.0:
            raise ValueError(
                f"GeneratorConfig.box_scale must be in [0.25, 2], got {self.box_scale}"
            )


class _Layout:
    """Boxes placed so far; new boxes prefer spots that overlap them least."""

    def __init__(self, rng: np.random.Generator, config: GeneratorConfig) -> None:
        self.rng, self.config = rng, config
        self.boxes: dict[str, tuple[float, float, float, float]] = {}

    def size(self, cls: str) -> tuple[float, float]:
        (w0, w1), (h0, h1) = BOX_SIZES[cls]
        k = self.config.box_scale
        w, h = float(self.rng.uniform(w0, w1)) * k, float(self.rng.uniform(h0, h1)) * k
        return round(w, 4), round(h, 4)

    def _overlap(self, box: tuple[float, float, float, float]) -> float:
        x, y, w, h = box
        total = 0.0
        for bx, by, bw, bh in self.boxes.values():
            dx = min(x + w, bx + bw) - max(x, bx)
            dy = min(y + h, by + bh) - max(y, by)
            if dx > 0 and dy > 0:
                total += dx * dy / min(w * h, bw * bh)
        return total

    def place(
        self,
        cls: str,
        anchor: tuple[float, float] | None = None,
        lo: float = 0.0,
        hi: float = math.inf,
    ) -> tuple[float, float] | None:
        """Put `cls` with its center at a distance in [lo, hi] from `anchor` (anywhere if
        None). Returns the center, or None when no such spot fits in the image."""
        w, h = self.size(cls)
        best, best_overlap = None, math.inf
        for _ in range(self.config.max_tries // 4):
            if anchor is not None and hi < _FAR:
                d = float(self.rng.uniform(lo, hi))
                angle = float(self.rng.uniform(0, 2 * math.pi))
                cx, cy = anchor[0] + d * math.cos(angle), anchor[1] + d * math.sin(angle)
            else:
                cx = float(self.rng.uniform(w / 2, 1 - w / 2))
                cy = float(self.rng.uniform(h / 2, 1 - h / 2))
            box = _box(cx, cy, w, h)
            if box is None:
                continue
            center = (box[0] + w / 2, box[1] + h / 2)
            if anchor is not None and not lo <= _dist(center, anchor) <= hi:
                continue
            overlap = self._overlap(box)
            if overlap < best_overlap:
                best, best_overlap = box, overlap
            if overlap == 0.0:
                break
        if best is None:
            return None
        self.boxes[cls] = best
        return (best[0] + best[2] / 2, best[1] + best[3] / 2)


# Rings reaching past this are sampled as "anywhere in the image, then filtered".
_FAR = 0.6


def _box(cx: float, cy: float, w: float, h: float) -> tuple[float, float, float, float] | None:
    """A 4-decimal box centered near (cx, cy) that lies inside the image, or None."""
    x, y = round(cx - w / 2, 4), round(cy - h / 2, 4)
    if x < 0 or y < 0 or x + w > 1 or y + h > 1:
        return None
    return (x, y, w, h)


def _dist(a: tuple[float, float], b: tuple[float, float]) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def _random_attributes(cls: str, vocabulary: Vocabulary, rng: np.random.Generator) -> dict:
    return {
        spec.name: spec.values[int(rng.integers(len(spec.values)))]
        for spec in vocabulary.attributes_of(cls)
    }


def _breakers(task: str) -> list[tuple[str, str]]:
    """Ways to make the task infeasible: (object, "remove" | "unusable")."""
    out: list[tuple[str, str]] = []
    for obj in ROUTES[task]:
        if obj == EITHER:
            out.append((EITHER, "unusable"))
            continue
        out.append((obj, "remove"))
        if obj in _TASK_USABLE.get(task, {}) or (obj in _USABLE and obj in _UNUSABLE):
            out.append((obj, "unusable"))
    return out


def draw_scene(
    task: str,
    rng: np.random.Generator,
    *,
    feasible: bool,
    vocabulary: Vocabulary | None = None,
    config: GeneratorConfig | None = None,
) -> Scene | None:
    """One scene for `task` (feasible or not), before the margin rule is applied; None when
    the layout drawn leaves no room for an object (the caller draws again)."""
    if task not in ROUTES:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(ROUTES)}")
    vocabulary = vocabulary or load_household().vocabulary
    config = config or GeneratorConfig()
    layout = _Layout(rng, config)
    attributes: dict[str, dict[str, str]] = {}
    absent: set[str] = set()

    if rng.random() < config.p_default_agent:
        agent = DEFAULT_AGENT
    else:
        x, y = rng.uniform(*config.agent_x), rng.uniform(*config.agent_y)
        agent = (round(float(x), 4), round(float(y), 4))
    layout.boxes["__agent__"] = (agent[0] - 0.02, agent[1] - 0.02, 0.04, 0.04)

    near_hi, far_lo = R - config.buffer, R + config.buffer
    position = agent
    usable = {**_USABLE, **_TASK_USABLE.get(task, {})}
    for stop in ROUTES[task]:
        if stop == EITHER:
            chosen = SOURCES[int(rng.integers(2))]
            other = SOURCES[1 - SOURCES.index(chosen)]
        else:
            chosen, other = stop, None
        near = rng.random() < config.p_near
        anchor_lo, anchor_hi = (0.05, near_hi) if near else (far_lo, math.inf)
        center = layout.place(chosen, position, anchor_lo, anchor_hi)
        if center is None:  # no spot that far or that near fits from here: draw again
            return None
        attributes[chosen] = {
            **_random_attributes(chosen, vocabulary, rng),
            **usable.get(chosen, {}),
        }
        if other is not None:
            roll = rng.random()
            attributes[other] = _random_attributes(other, vocabulary, rng)
            if roll < config.p_other_source_usable:
                # Usable too, so the oracle compares distances: put it clearly farther.
                d = _dist(center, position)  # type: ignore[arg-type]
                spot = layout.place(other, position, d + config.buffer)
                if spot is not None:
                    attributes[other].update(usable[other])
                else:
                    attributes[other].update(_UNUSABLE[other])
                    if layout.place(other) is None:
                        return None
            elif roll < config.p_other_source_usable + config.p_other_source_absent:
                del attributes[other]
                absent.add(other)
            else:
                attributes[other].update(_UNUSABLE[other])
                if layout.place(other) is None:
                    return None
        if _dist(center, position) > R:  # type: ignore[arg-type]
            position = center  # the oracle's plan moves there

    for cls in vocabulary.class_names:
        if cls in attributes or cls in absent:
            continue
        if rng.random() < config.p_distractor and layout.place(cls) is not None:
            attributes[cls] = _random_attributes(cls, vocabulary, rng)

    if not feasible:
        breakers = _breakers(task)
        obj, how = breakers[int(rng.integers(len(breakers)))]
        if obj == EITHER:
            for source in SOURCES:
                if source in attributes and rng.random() < 0.5:
                    del attributes[source]
                elif source in attributes:
                    attributes[source].update(_UNUSABLE[source])
        elif how == "remove":
            attributes.pop(obj, None)
        else:
            attributes[obj].update(_UNUSABLE[obj])

    classes = list(attributes)
    order = rng.permutation(len(classes))  # detectors list objects in no particular order
    objects = [
        {
            "class": classes[i],
            "bbox": list(layout.boxes[classes[i]]),
            "attributes": attributes[classes[i]],
        }
        for i in order
    ]
    return Scene.from_dict(
        {"objects": objects, "agent": {"x": agent[0], "y": agent[1]}}, vocabulary
    )


def generate(
    task: Task,
    rng: np.random.Generator,
    *,
    feasible: bool = True,
    config: GeneratorConfig | None = None,
    vocabulary: Vocabulary | None = None,
) -> tuple[Scene, OracleLabel]:
    """A scene for `task` that passes the margin rule, with its oracle label."""
    config = config or GeneratorConfig()
    for _ in range(config.max_tries):
        scene = draw_scene(task.name, rng, feasible=feasible, vocabulary=vocabulary, config=config)
        if scene is None:
            continue
        label = annotate(task, scene)
        if label.kept and label.feasible == feasible:
            return scene, label
    raise RuntimeError(
        f"no {task.name} scene passed the margin rule in {config.max_tries} draws; "
        "the generator's configuration cannot make this task's scenes"
    )
