"""Shared data for the AOG-LSTM and generation tests: a tiny domain with a 3-branch or-node,
and small seeded household splits labelled by the oracle."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from ml.domain.domain import Domain, load_domain
from ml.domain.scene import Scene
from ml.household import load_household
from ml.household.generator import generate
from ml.samples import AnnotatedSample

TINY_VOCABULARY = {
    "name": "tiny",
    "actions": ["move_to", "grasp", "pour_into"],
    "objects": ["cup", "pot", "kettle", "tap"],
    "classes": {
        "cup": {"content": ["empty", "water"]},
        "pot": {"content": ["empty", "water"]},
        "kettle": {"content": ["empty", "water"]},
        "tap": {},
    },
}
# `fill` has a 3-way or-node (three sources); `grab` only 2-way ones.
TINY_TASKS = """
Reach(X) = O{ move_to(X) | ε }
task 1 fill "fill the cup" seen =
    O{ A[ Reach(cup), grasp(cup),
          O{ A[Reach(pot), pour_into(cup)] | A[Reach(kettle), pour_into(cup)]
             | A[Reach(tap), pour_into(cup)] } ]
       | task_fail(task_fail) }
task 2 grab "grab the cup" seen =
    O{ A[ Reach(cup), grasp(cup) ] | task_fail(task_fail) }
"""


def tiny_domain(folder: Path) -> Domain:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "vocabulary.json").write_text(json.dumps(TINY_VOCABULARY))
    (folder / "tasks.aog").write_text(TINY_TASKS)
    return load_domain(folder)


def tiny_scene(domain: Domain, i: int) -> Scene:
    """Scene i of the tiny domain: the cup moves along x, the pot is empty or full."""
    content = ["empty", "water"]
    return Scene.from_dict(
        {
            "objects": [
                {"class": "cup", "bbox": [0.05 * (i % 5), 0.5, 0.1, 0.1]},
                {
                    "class": "pot",
                    "bbox": [0.6, 0.1, 0.1, 0.1],
                    "attributes": {"content": content[i % 2]},
                },
                {"class": "kettle", "bbox": [0.3, 0.7, 0.1, 0.1]},
                {"class": "tap", "bbox": [0.8, 0.8, 0.1, 0.1]},
            ]
        },
        domain.vocabulary,
    )


@functools.cache
def household_split(
    per_task: int, seed: int, seen: bool = True, fail_rate: float = 0.15
) -> tuple[AnnotatedSample, ...]:
    """`per_task` oracle-annotated samples for each seen (or unseen) household task."""
    domain = load_household()
    out = []
    for task in domain.tasks.values():
        if task.seen != seen:
            continue
        rng = np.random.default_rng([seed, task.index])
        for _ in range(per_task):
            scene, label = generate(task, rng, feasible=rng.random() >= fail_rate)
            out.append(AnnotatedSample(task.name, scene, tuple(label.choices)))
    return tuple(out)
