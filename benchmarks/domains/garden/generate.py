"""Scenes and oracle labels for the garden domain (a second domain, unlike the household one).

    python benchmarks/domains/garden/generate.py --seed 0 --out /tmp/garden

writes train.jsonl (18 annotated scenes per seen task), val.jsonl (20 per seen task),
pool.jsonl (unlabeled, `choices: null`, 260 per task, unseen tasks included), test.jsonl
(70 per seen task) and test_unseen.jsonl (25 per unseen task): rows in the format of
`aogplan import scenes`. The oracle walks each task's AOG with a simulator of the domain:

- near(X): X is held, or X's centre lies within R = 0.15 of the agent (the household: 0.25);
- Go(X) = O{ walk_to(X) | ε }: walk iff X is not near now;
- an optional step O{ a(X) | ε } (open, pour_out): take it iff it can be done now;
- GetWater = O{ FromTap | FromBarrel | FromWell }: of the sources that can fill the can, the
  one nearest to the agent now;
- the root O{ plan | task_fail }: the plan iff it executes.

A scene whose closest call is within MIN_MARGIN of going the other way is drawn again, and a
task's scenes follow the household benchmark's balance rules (15% infeasible; every branch of
every or-node in at least 10% of the scenes that reach it), redrawn until they do.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[3]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ml.domain.aog import AND, AOG, LEAF, TASK_FAIL_ACTION, AtomicAction  # noqa: E402
from ml.domain.domain import Domain, load_domain  # noqa: E402

FOLDER = Path(__file__).resolve().parent
R = 0.15
MIN_MARGIN = 0.02
SIZES = {"train": 18, "val": 20, "pool": 260, "test": 70, "test_unseen": 25}
SPLIT_CODES = {"train": 1, "val": 2, "pool": 3, "test": 4, "test_unseen": 5}
SOURCES = ("tap", "rain_barrel", "well")
# How often an attribute takes its non-default value when the scene is drawn.
P_OTHER = {
    ("watering_can", "level"): 0.4,
    ("tap", "valve"): 0.4,
    ("tap", "supply"): 0.35,
    ("rain_barrel", "level"): 0.4,
    ("well", "lid"): 0.4,
    ("well", "level"): 0.4,
    ("rose", "soil"): 0.3,
    ("tomato", "soil"): 0.3,
    ("hedge", "shape"): 0.15,
    ("shed", "lock"): 0.15,
}
P_MISSING = 0.07  # each object a task names is left out of its scene this often
P_NEAR = 0.45  # an object is placed within R of the one before it on the task's route
P_DISTRACTOR = 0.25
FAIL_SHARE = 0.15  # of a task's scenes, infeasible ones
MIN_BALANCED = 10  # smaller sets are not balance-checked
MIN_BRANCH_SHARE = 0.1


class Failed(Exception):
    """A step whose precondition does not hold."""


@dataclass
class World:
    positions: dict[str, tuple[float, float]]
    attrs: dict[str, dict[str, str]]
    agent: tuple[float, float]
    held: set[str] = field(default_factory=set)

    def copy(self) -> World:
        return World(
            dict(self.positions),
            {k: dict(v) for k, v in self.attrs.items()},
            self.agent,
            set(self.held),
        )

    def distance(self, obj: str) -> float:
        (x, y), (ax, ay) = self.positions[obj], self.agent
        return math.hypot(x - ax, y - ay)

    def near(self, obj: str) -> bool:
        return obj in self.held or (obj in self.positions and self.distance(obj) <= R)

    def usable(self, source: str) -> bool:
        a = self.attrs.get(source)
        if a is None:
            return False
        if source == "tap":
            return a["valve"] == "open" and a["supply"] == "on"
        if source == "rain_barrel":
            return a["level"] == "full"
        return a["lid"] == "open" and a["level"] == "full"

    def step(self, step: AtomicAction) -> None:
        """Execute one atomic action or raise Failed."""
        act, obj = step.action, step.object
        if obj not in self.positions:
            raise Failed(f"no {obj}")
        attrs = self.attrs[obj]
        if act == "walk_to":
            self.agent = self.positions[obj]
            return
        if act == "put_back":
            if obj not in self.held:
                raise Failed(f"{obj} not held")
            self.held.discard(obj)
            return
        if not self.near(obj):
            raise Failed(f"{obj} not near")
        can = self.attrs.get("watering_can", {})
        if act == "take":
            if obj in self.held or len(self.held) >= 2:
                raise Failed("cannot take")
            self.held.add(obj)
        elif act == "open":
            key = "valve" if obj == "tap" else "lid"
            if attrs.get(key) != "closed":
                raise Failed("not closed")
            attrs[key] = "open"
        elif act == "fill":
            if "watering_can" not in self.held or can["level"] != "empty" or not self.usable(obj):
                raise Failed("cannot fill")
            can["level"] = "full"
            if obj == "rain_barrel":
                attrs["level"] = "empty"
        elif act == "pour_out":
            if obj not in self.held or attrs["level"] != "full":
                raise Failed("nothing to pour out")
            attrs["level"] = "empty"
        elif act == "water":
            if "watering_can" not in self.held or can["level"] != "full":
                raise Failed("no water")
            can["level"] = "empty"
            attrs["soil"] = "wet"
        elif act == "cut":
            if "shears" not in self.held or attrs["shape"] != "wild":
                raise Failed("cannot cut")
            attrs["shape"] = "trimmed"
        elif act == "unlock":
            if "key" not in self.held or attrs["lock"] != "locked":
                raise Failed("cannot unlock")
            attrs["lock"] = "unlocked"
        elif act == "sweep":
            if "broom" not in self.held:
                raise Failed("no broom")
        else:
            raise Failed(f"unknown action {act}")


class Oracle:
    """Walks one task's AOG, deciding each or-node by the rules of the module docstring."""

    def __init__(self, aog: AOG) -> None:
        self.aog = aog
        self.margin = math.inf

    def run(self, index: int, world: World, choices: list[int], plan: list[AtomicAction]) -> None:
        node = self.aog.nodes[index]
        if node.type == LEAF:
            if node.atomic != TASK_FAIL_ACTION:
                world.step(node.atomic)
            plan.append(node.atomic)
        elif node.type == AND:
            for child in node.children:
                self.run(child, world, choices, plan)
        else:
            branch = self.decide(node, world)
            choices.append(branch)
            self.run(node.children[branch], world, choices, plan)

    def _try(self, index: int, world: World) -> World | None:
        trial = world.copy()
        try:
            self.run(index, trial, [], [])
        except Failed:
            return None
        return trial

    def decide(self, node: Any, world: World) -> int:
        kids = [self.aog.nodes[c] for c in node.children]
        if kids[-1].atomic == TASK_FAIL_ACTION:  # the root: the plan iff it executes
            return 0 if self._try(kids[0].index, world) is not None else len(kids) - 1
        empty = [k.type == AND and not k.children for k in kids]
        if len(kids) == 2 and empty[1] and kids[0].type == LEAF:
            step = kids[0].atomic
            if step.action == "walk_to":
                if step.object in world.positions and step.object not in world.held:
                    self.margin = min(self.margin, abs(world.distance(step.object) - R))
                return 1 if world.near(step.object) else 0
            return 0 if self._try(kids[0].index, world) is not None else 1
        # A choice between sub-graphs (the water sources): usable ones, nearest first.
        options = []
        for k in kids:
            if self._try(k.index, world) is not None:
                source = next(a.object for a in self.aog.leaves_under(k.index))
                options.append((world.distance(source), k.index))
        if not options:
            return 0  # none works: the plan fails here, and the root chose task_fail
        options.sort()
        if len(options) > 1:
            self.margin = min(self.margin, options[1][0] - options[0][0])
        return node.children.index(options[0][1])


def label(aog: AOG, scene: dict[str, Any]) -> tuple[list[int], list[AtomicAction], float]:
    """The oracle's choices and plan for a scene (JSON form), and its margin."""
    positions, attrs = {}, {}
    for obj in scene["objects"]:
        x, y, w, h = obj["bbox"]
        positions[obj["class"]] = (x + w / 2, y + h / 2)
        attrs[obj["class"]] = dict(obj["attributes"])
    world = World(positions, attrs, (scene["agent"]["x"], scene["agent"]["y"]))
    oracle = Oracle(aog)
    choices: list[int] = []
    plan: list[AtomicAction] = []
    oracle.run(0, world, choices, plan)
    if aog.plan(choices) != plan:
        raise AssertionError(f"{aog.task}: choices {choices} do not give the plan")
    return choices, plan, oracle.margin


def _route(aog: AOG) -> list[str]:
    out: list[str] = []
    for a in aog.leaves():
        if a != TASK_FAIL_ACTION and a.object not in out:
            out.append(a.object)
    return out


def draw_scene(rng: random.Random, domain: Domain, task: str) -> dict[str, Any]:
    vocabulary = domain.vocabulary
    route = _route(domain.task(task).aog)
    agent = (round(rng.uniform(0.05, 0.95), 4), round(rng.uniform(0.05, 0.95), 4))
    present = [o for o in route if rng.random() >= P_MISSING]
    present += [c for c in vocabulary.class_names if c not in route and rng.random() < P_DISTRACTOR]
    objects, anchor, centres = [], agent, []
    for cls in present:
        for _ in range(200):
            if rng.random() < P_NEAR:
                r, t = rng.uniform(0.03, R - 0.03), rng.uniform(0, 2 * math.pi)
                cx, cy = anchor[0] + r * math.cos(t), anchor[1] + r * math.sin(t)
            else:
                cx, cy = rng.uniform(0.06, 0.94), rng.uniform(0.06, 0.94)
            if (
                0.06 <= cx <= 0.94
                and 0.06 <= cy <= 0.94
                and all(math.hypot(cx - x, cy - y) > 0.04 for x, y in centres)
            ):
                break
        centres.append((cx, cy))
        w, h = round(rng.uniform(0.04, 0.1), 4), round(rng.uniform(0.04, 0.1), 4)
        bbox = [round(cx - w / 2, 4), round(cy - h / 2, 4), w, h]
        attributes = {
            spec.name: spec.values[1]
            if rng.random() < P_OTHER.get((cls, spec.name), 0.5)
            else spec.values[0]
            for spec in vocabulary.attributes_of(cls)
        }
        objects.append({"class": cls, "bbox": bbox, "attributes": attributes})
        anchor = (cx, cy)
    rng.shuffle(objects)
    return {"objects": objects, "agent": {"x": agent[0], "y": agent[1]}}


def _draw_task(domain: Domain, task: Any, n: int, stream: int) -> list[tuple[Any, Any, Any]]:
    """n labeled scenes for one task: FAIL_SHARE of them infeasible, and (from MIN_BALANCED
    scenes on) every branch of every or-node chosen in at least MIN_BRANCH_SHARE of the
    scenes that reach it: the balance rules of the household benchmark (spec §6)."""
    k = round(FAIL_SHARE * n) if n >= MIN_BALANCED else None
    for attempt in range(200):
        rng = random.Random(stream * 7919 + attempt)
        feasible: list[tuple[Any, Any, Any]] = []
        infeasible: list[tuple[Any, Any, Any]] = []
        while len(feasible) + len(infeasible) < n:
            scene = draw_scene(rng, domain, task.name)
            choices, plan, margin = label(task.aog, scene)
            if margin < MIN_MARGIN:
                continue
            bucket = infeasible if plan == [TASK_FAIL_ACTION] else feasible
            if k is not None and len(bucket) >= (k if bucket is infeasible else n - k):
                continue
            bucket.append((scene, choices, plan))
        drawn = feasible + infeasible
        rng.shuffle(drawn)
        if k is None or _balanced(task.aog, [c for _, c, _ in drawn]):
            return drawn
    raise RuntimeError(f"{task.name}: no balanced draw of {n} scenes")


def _balanced(aog: AOG, labels: list[list[int]]) -> bool:
    counts: dict[int, list[int]] = {}
    for choices in labels:
        walk = aog.walk(choices)
        for or_node, branch in zip(walk.or_nodes, choices, strict=True):
            counts.setdefault(or_node, [0] * aog.n_branches(or_node))[branch] += 1
    return all(c >= MIN_BRANCH_SHARE * sum(row) for row in counts.values() for c in row)


def build(seed: int, domain: Domain | None = None, sizes: dict[str, int] | None = None):
    """split -> rows (dicts in the import format)."""
    domain = domain or load_domain(FOLDER)
    sizes = {**SIZES, **(sizes or {})}
    out: dict[str, list[dict[str, Any]]] = {}
    for split, per_task in sizes.items():
        rows: list[dict[str, Any]] = []
        for task in domain.tasks.values():
            wanted = (
                split == "pool"
                or (split == "test_unseen" and not task.seen)
                or (split not in ("pool", "test_unseen") and task.seen)
            )
            if not wanted:
                continue
            stream = seed * 1_000_003 + SPLIT_CODES[split] * 1_009 + task.index
            for scene, choices, plan in _draw_task(domain, task, per_task, stream):
                labeled = split != "pool"
                rows.append(
                    {
                        "id": f"garden-{split}-{len(rows) + 1:05d}",
                        "split": split,
                        "task": task.name,
                        "scene": scene,
                        "choices": choices if labeled else None,
                        "plan": [str(a) for a in plan] if labeled else None,
                        "feasible": plan != [TASK_FAIL_ACTION] if labeled else None,
                        "source": "synthetic",
                    }
                )
        out[split] = rows
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    print(f"garden benchmark, seed {args.seed}")
    args.out.mkdir(parents=True, exist_ok=True)
    for split, rows in build(args.seed).items():
        path = args.out / f"{split}.jsonl"
        with path.open("w", encoding="utf-8") as f:
            for row in rows:
                f.write(json.dumps(row) + "\n")
        labeled = [r for r in rows if r["feasible"] is not None]
        feasible = sum(r["feasible"] for r in labeled)
        print(f"{path}: {len(rows)} rows" + (f", {feasible} feasible" if labeled else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
