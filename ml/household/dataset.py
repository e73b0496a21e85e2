"""The household benchmark (spec §6): seeded splits written as JSONL + PNG, and their reader.

    aogplan data build --seed 0 --out data/benchmark      # or:
    from ml.household.dataset import build_benchmark, read_split
    stats = build_benchmark(0, "data/benchmark")
    train = read_split("data/benchmark/train.jsonl")

Each (split, task) gets its own seed stream, so splits never share scenes and a split does
not change when another one's size does. Within a stream the samples are drawn by the
generator; a stream whose samples miss §6's balance (every or-node branch chosen in at least
10% of the samples that reach it, infeasible in 8-20%) is drawn again with the next attempt
number, so every built split meets the rules by construction and a test checks it.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ml.domain.aog import AtomicAction
from ml.domain.domain import Domain, Task
from ml.domain.scene import Scene
from ml.domain.vocabulary import TASK_FAIL
from ml.household import load_household
from ml.household.generator import GeneratorConfig, generate
from ml.household.oracle import OracleLabel
from ml.household.render import IMAGE_SIZE, render_png
from ml.household.stats import (
    MAX_FAIL_SHARE,
    MIN_BRANCH_SHARE,
    MIN_FAIL_SHARE,
    balance_problems,
    split_stats,
)
from ml.samples import AnnotatedSample, PlanSample, PoolItem

DEFAULT_SEED = 0  # the seed of the recorded benchmark (docs, demo data)
SPLITS = ("train", "val", "pool", "test", "test_unseen")
LABELED_SPLITS = ("train", "val", "test", "test_unseen")
# Stable numbers for the seed streams: (seed, split code, task number, attempt).
_SPLIT_CODES = {
    "train": 1,
    "val": 2,
    "pool": 3,
    "test": 4,
    "test_unseen": 5,
    "extra": 6,
    "shifted": 7,
}
# The shifted test set: the same rules and tasks, scenes from another distribution. The agent
# always starts away from the default, in the far half of the room (top of the image), and
# every box is 35% larger than the benchmark's: what a robot meets in a room the annotators
# never saw. Robustness is measured on it, not assumed.
SHIFTED_CONFIG = GeneratorConfig(
    p_default_agent=0.0, agent_x=(0.05, 0.95), agent_y=(0.05, 0.45), box_scale=1.35
)
FAIL_RATE = 0.15  # the share of infeasible samples per task aimed at (spec §6: 8-20%)
MAX_ATTEMPTS = 100
# Below this many samples per task the 10% rules cannot hold (one sample is already > 10%
# of fewer than 10), so a smaller set is drawn once, unchecked.
MIN_BALANCED = 10


@dataclass(frozen=True)
class SplitSpec:
    name: str
    seen: bool  # tasks 1-12 (seen) or 13-15 (unseen); None-like "all" when both is set
    total: int | None = None  # spread over the tasks ...
    per_task: int | None = None  # ... or this many per task
    unseen_too: bool = False  # the pool pairs scenes with every task, seen and unseen
    labeled: bool = True


# The paper's sizes (215 annotated, 2,600 generated, 983 test), spec §6.
SPLIT_SPECS = (
    SplitSpec("train", seen=True, total=215),
    SplitSpec("val", seen=True, per_task=20),
    SplitSpec("pool", seen=True, total=2600, unseen_too=True, labeled=False),
    SplitSpec("test", seen=True, total=983),
    SplitSpec("test_unseen", seen=False, per_task=25),
)


@dataclass(frozen=True)
class Sample:
    """One row of a split file: a scene for a task, with the oracle's label unless pool."""

    id: str
    split: str
    task: str
    scene: Scene
    image: str | None = None
    image_size: tuple[int, int] = IMAGE_SIZE
    choices: tuple[int, ...] | None = None
    plan: tuple[AtomicAction, ...] | None = None
    feasible: bool | None = None
    source: str = "synthetic"

    @property
    def labeled(self) -> bool:
        return self.choices is not None

    def to_row(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "split": self.split,
            "task": self.task,
            "scene": self.scene.to_dict(),
            "image": self.image,
            "image_size": list(self.image_size),
            "choices": list(self.choices) if self.choices is not None else None,
            "plan": [str(a) for a in self.plan] if self.plan is not None else None,
            "feasible": self.feasible,
            "source": self.source,
        }

    @classmethod
    def from_row(cls, row: Any, domain: Domain) -> Sample:
        """Validate one row: known task, a valid scene, choices that parse to the plan."""
        if not isinstance(row, dict):
            raise ValueError("a row is a JSON object")
        for key in ("id", "task", "scene"):
            if key not in row:
                raise ValueError(f"missing field {key!r}")
        task = domain.task(row["task"]) if row["task"] in domain.tasks else None
        if task is None:
            raise ValueError(
                f"unknown task {row['task']!r}; allowed: {', '.join(domain.task_names)}"
            )
        scene = Scene.from_dict(row["scene"], domain.vocabulary)
        choices = plan = None
        if row.get("choices") is not None:
            choices = tuple(row["choices"])
            plan = tuple(task.aog.plan(choices))
            if row.get("plan") is not None:
                given = [str(AtomicAction.parse(a)) for a in row["plan"]]
                if given != [str(a) for a in plan]:
                    raise ValueError(
                        f"plan {given} is not the plan of choices {list(choices)}: "
                        f"{[str(a) for a in plan]}"
                    )
        size = row.get("image_size") or IMAGE_SIZE
        feasible = row.get("feasible")
        if plan is not None:
            planned = all(a.action != TASK_FAIL for a in plan)
            if feasible is not None and feasible != planned:
                raise ValueError(f"feasible is {feasible} but the plan says {planned}")
            feasible = planned
        return cls(
            id=str(row["id"]),
            split=str(row.get("split", "")),
            task=task.name,
            scene=scene,
            image=row.get("image"),
            image_size=(int(size[0]), int(size[1])),
            choices=choices,
            plan=plan,
            feasible=feasible,
            source=str(row.get("source", "synthetic")),
        )

    def annotated(self) -> AnnotatedSample:
        self._require_label()
        return AnnotatedSample(self.task, self.scene, self.choices, sample_id=self.id)  # type: ignore[arg-type]

    def plan_sample(self) -> PlanSample:
        self._require_label()
        return PlanSample(self.task, self.scene, self.plan, sample_id=self.id)  # type: ignore[arg-type]

    def pool_item(self) -> PoolItem:
        return PoolItem(self.task, self.scene, sample_id=self.id)

    def _require_label(self) -> None:
        if not self.labeled:
            raise ValueError(f"sample {self.id} ({self.split}) is unlabeled")


def read_split(path: str | Path, domain: Domain | None = None) -> list[Sample]:
    """Read a split file; a bad row raises ValueError naming the file, line and problem."""
    domain = domain or load_household()
    path = Path(path)
    samples = []
    with path.open(encoding="utf-8") as f:
        for line_no, line in enumerate(f, 1):
            if not line.strip():
                continue
            try:
                samples.append(Sample.from_row(json.loads(line), domain))
            except (ValueError, KeyError) as exc:
                message = exc.args[0] if isinstance(exc, KeyError) else str(exc)
                raise ValueError(f"{path} line {line_no}: {message}") from None
    return samples


# -- building ------------------------------------------------------------------------------


def _allocate(total: int, tasks: Sequence[Task]) -> dict[str, int]:
    """`total` spread over the tasks as evenly as it goes, the earlier tasks taking the rest."""
    base, rest = divmod(total, len(tasks))
    return {t.name: base + (1 if i < rest else 0) for i, t in enumerate(tasks)}


def n_infeasible(n: int) -> int:
    """How many of a task's n samples are infeasible: FAIL_RATE of them, inside §6's bounds
    and, for the root or-node's own 10% rule, at least 10%."""
    low = math.ceil(max(MIN_FAIL_SHARE, MIN_BRANCH_SHARE) * n)
    high = math.floor(MAX_FAIL_SHARE * n)
    return min(max(round(FAIL_RATE * n), low), high) if low <= high else round(FAIL_RATE * n)


def _draw_task_samples(
    task: Task, n: int, stream: Sequence[int], config: GeneratorConfig, *, balanced: bool
) -> list[tuple[Scene, OracleLabel]]:
    """n scenes for one task from one seed stream, redrawn until they meet the balance rules
    (when `balanced`; tiny sets cannot always)."""
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([*stream, attempt])
        k = n_infeasible(n)
        infeasible = set(rng.permutation(n)[:k].tolist())
        drawn = [generate(task, rng, feasible=i not in infeasible, config=config) for i in range(n)]
        if not balanced or not balance_problems(task, [label.choices for _, label in drawn]):
            return drawn
    raise RuntimeError(
        f"{task.name}: no draw of {n} samples met the balance rules in {MAX_ATTEMPTS} attempts"
    )


def _fingerprint(scene: Scene) -> str:
    return json.dumps(scene.to_dict(), sort_keys=True)


def build_samples(
    seed: int,
    *,
    domain: Domain | None = None,
    train_per_task: int | None = None,
    splits: Sequence[str] | None = None,
    config: GeneratorConfig | None = None,
) -> dict[str, list[Sample]]:
    """The splits' samples for `seed` (all of them unless `splits` names some), labeled
    (pool rows carry no label), no images. A split's samples do not depend on which other
    splits are built."""
    domain = domain or load_household()
    config = config or GeneratorConfig()
    wanted = _checked_splits(splits)
    out: dict[str, list[Sample]] = {}
    seen_scenes: dict[str, str] = {}
    for spec in SPLIT_SPECS:
        if spec.name not in wanted:
            continue
        tasks = [t for t in domain.tasks.values() if t.seen == spec.seen or spec.unseen_too]
        if spec.name == "train" and train_per_task is not None:
            counts = {t.name: train_per_task for t in tasks}
        elif spec.per_task is not None:
            counts = {t.name: spec.per_task for t in tasks}
        else:
            counts = _allocate(spec.total or 0, tasks)
        samples: list[Sample] = []
        for task in tasks:
            stream = (seed, _SPLIT_CODES[spec.name], task.index)
            for scene, label in _draw_task_samples(
                task, counts[task.name], stream, config, balanced=counts[task.name] >= MIN_BALANCED
            ):
                sample_id = f"{spec.name}-{len(samples) + 1:05d}"
                key = _fingerprint(scene)
                if key in seen_scenes:  # a continuous draw repeating is a bug, not bad luck
                    raise RuntimeError(f"{sample_id} repeats the scene of {seen_scenes[key]}")
                seen_scenes[key] = sample_id
                samples.append(_sample(sample_id, spec, task, scene, label))
        out[spec.name] = samples
    return out


def _checked_splits(splits: Sequence[str] | None) -> tuple[str, ...]:
    if splits is None:
        return SPLITS
    unknown = [s for s in splits if s not in SPLITS] or ([] if splits else [""])
    if unknown:
        raise ValueError(f"unknown split {unknown[0]!r}; allowed: {', '.join(SPLITS)}")
    return tuple(splits)


def _sample(
    sample_id: str, spec: SplitSpec, task: Task, scene: Scene, label: OracleLabel
) -> Sample:
    return Sample(
        id=sample_id,
        split=spec.name,
        task=task.name,
        scene=scene,
        choices=label.choices if spec.labeled else None,
        plan=label.plan if spec.labeled else None,
        feasible=label.feasible if spec.labeled else None,
    )


def extra_train(
    n: int, seed: int, *, domain: Domain | None = None, config: GeneratorConfig | None = None
) -> list[Sample]:
    """n more oracle-annotated training samples over tasks 1-12 (for a learning curve).

    Its own seed stream, so it shares no scene with the benchmark's splits; sample k of the
    round-robin over tasks is drawn from its own stream, so extra_train(n) is a prefix of
    extra_train(m) for n < m (nested learning-curve sets). Not balance-checked: a small
    set cannot always meet §6, and nesting matters more here."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    domain = domain or load_household()
    config = config or GeneratorConfig()
    tasks = [t for t in domain.tasks.values() if t.seen]
    samples = []
    spec = SplitSpec("extra", seen=True)
    for k in range(n):
        task = tasks[k % len(tasks)]
        rng = np.random.default_rng([seed, _SPLIT_CODES["extra"], task.index, k // len(tasks)])
        scene, label = generate(task, rng, feasible=rng.random() >= FAIL_RATE, config=config)
        samples.append(_sample(f"extra-{k + 1:05d}", spec, task, scene, label))
    return samples


def shifted_test(
    per_task: int = 60,
    seed: int = DEFAULT_SEED,
    *,
    domain: Domain | None = None,
    config: GeneratorConfig = SHIFTED_CONFIG,
) -> list[Sample]:
    """`per_task` oracle-labeled scenes for every task (seen and unseen) from the shifted
    distribution, balanced like test (§6); its own seed stream (split code 7)."""
    domain = domain or load_household()
    spec = SplitSpec("shifted", seen=True, unseen_too=True)
    samples: list[Sample] = []
    for task in domain.tasks.values():
        stream = (seed, _SPLIT_CODES["shifted"], task.index)
        drawn = _draw_task_samples(
            task, per_task, stream, config, balanced=per_task >= MIN_BALANCED
        )
        for scene, label in drawn:
            samples.append(_sample(f"shifted-{len(samples) + 1:05d}", spec, task, scene, label))
    return samples


# -- writing -------------------------------------------------------------------------------


def _render_one(job: tuple[dict, str]) -> None:
    scene_dict, path = job
    render_png(Scene.from_dict(scene_dict, load_household().vocabulary), path)


def build_benchmark(
    seed: int,
    out_dir: str | Path,
    *,
    train_per_task: int | None = None,
    images: bool = True,
    splits: Sequence[str] | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Write every split (or those `splits` names) as `OUT/<split>.jsonl`, the images and
    `OUT/stats.json`; return the statistics. The same seed writes the same bytes."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if train_per_task is not None and train_per_task < 1:
        raise ValueError(f"train_per_task must be >= 1, got {train_per_task}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    domain = load_household()
    _checked_splits(splits)
    built = build_samples(seed, domain=domain, train_per_task=train_per_task, splits=splits)
    out.mkdir(parents=True, exist_ok=True)
    jobs = []
    if images:
        (out / "images").mkdir(exist_ok=True)
    for name, samples in built.items():
        rows = []
        for s in samples:
            row = s.to_row()
            if images:
                row["image"] = f"images/{s.id}.png"
                jobs.append((row["scene"], str(out / row["image"])))
            rows.append(json.dumps(row, separators=(", ", ": ")))
        (out / f"{name}.jsonl").write_text("\n".join(rows) + "\n", encoding="utf-8")
    if jobs:
        workers = workers or min(4, os.cpu_count() or 1)
        if workers > 1:
            with ProcessPoolExecutor(workers) as pool:
                list(pool.map(_render_one, jobs, chunksize=64))
        else:
            for job in jobs:
                _render_one(job)
    stats = {
        "seed": seed,
        "images": images,
        "splits": {name: split_stats(samples, domain) for name, samples in built.items()},
    }
    (out / "stats.json").write_text(json.dumps(stats, indent=1) + "\n", encoding="utf-8")
    return stats
