"""Test data: scenes and annotations made by the household generator and oracle (seeded)."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from app.models import Annotation, Scene
from app.storage.annotations import save_annotation
from app.storage.scenes import create_scene
from ml.domain.domain import Domain
from ml.household.generator import generate

SEEN_TASKS = ("pour_water", "make_tea", "clean_board", "put_clothes_closet")


def oracle_scene(domain: Domain, task: str, seed: int, *, feasible: bool = True):  # type: ignore[no-untyped-def]
    """A scene for `task` that passes the margin rule, and the oracle's label for it."""
    return generate(domain.task(task), np.random.default_rng(seed), feasible=feasible)


def make_scene(
    session: Session,
    domain: Domain,
    *,
    task: str = "pour_water",
    seed: int = 0,
    split: str = "train",
    feasible: bool = True,
    **fields,
) -> Scene:
    scene, _ = oracle_scene(domain, task, seed, feasible=feasible)
    data = scene.to_dict()
    return create_scene(
        session,
        domain,
        objects=data["objects"],
        agent=data["agent"],
        split=split,
        task=task,
        **fields,
    )


def make_annotated(
    session: Session,
    domain: Domain,
    *,
    task: str = "pour_water",
    seed: int = 0,
    split: str = "train",
    feasible: bool = True,
    annotator: str = "tester",
) -> tuple[Scene, Annotation]:
    """A scene with the oracle's annotation for `task`."""
    scene_ml, label = oracle_scene(domain, task, seed, feasible=feasible)
    data = scene_ml.to_dict()
    scene = create_scene(
        session, domain, objects=data["objects"], agent=data["agent"], split=split, task=task
    )
    annotation = save_annotation(
        session, scene_id=scene.id, task=task, choices=list(label.choices), annotator=annotator
    )
    return scene, annotation


def make_dataset(
    session: Session,
    domain: Domain,
    *,
    per_task: int = 6,
    val_per_task: int = 2,
    pool_per_task: int = 3,
    tasks: tuple[str, ...] = SEEN_TASKS,
) -> None:
    """A tiny benchmark: annotated train and val scenes (one in six infeasible), pool scenes."""
    seed = 1000
    for task in tasks:
        for i in range(per_task):
            make_annotated(session, domain, task=task, seed=seed, feasible=i % 6 != 5)
            seed += 1
        for _ in range(val_per_task):
            make_annotated(session, domain, task=task, seed=seed, split="val")
            seed += 1
        for _ in range(pool_per_task):
            make_scene(session, domain, task=task, seed=seed, split="pool")
            seed += 1


def write_benchmark(
    folder, domain: Domain, *, per_split: dict[str, int] | None = None, images: bool = True
) -> dict[str, list[dict]]:  # type: ignore[no-untyped-def]
    """A miniature `aogplan data build` folder: <split>.jsonl (+ images/), seeded."""
    import json
    from pathlib import Path

    from ml.household.render import render_png

    folder = Path(folder)
    per_split = per_split or {"train": 4, "val": 2, "test": 2, "test_unseen": 1, "pool": 3}
    tasks = {"test_unseen": ("pour_water_dispenser",)}
    (folder / "images").mkdir(parents=True, exist_ok=True)
    written: dict[str, list[dict]] = {}
    seed = 5000
    for split, n in per_split.items():
        rows = []
        for i in range(n):
            names = tasks.get(split, SEEN_TASKS)
            task = names[i % len(names)]
            scene, label = oracle_scene(domain, task, seed)
            row_id = f"{split}-{i + 1:05d}"
            labeled = split != "pool"
            row = {
                "id": row_id,
                "split": split,
                "task": task,
                "scene": scene.to_dict(),
                "image": None,
                "image_size": [640, 480],
                "choices": list(label.choices) if labeled else None,
                "plan": [str(a) for a in label.plan] if labeled else None,
                "feasible": label.feasible if labeled else None,
                "source": "synthetic",
            }
            if images:
                row["image"] = f"images/{row_id}.png"
                render_png(scene, folder / row["image"])
            rows.append(row)
            seed += 1
        folder.mkdir(parents=True, exist_ok=True)
        (folder / f"{split}.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        written[split] = rows
    (folder / "stats.json").write_text("{}\n")
    return written
