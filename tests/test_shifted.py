"""The shifted test set of the household benchmark: the same rules and balance, scenes from
another distribution (agents in the far half of the room, larger boxes), seeded."""

from __future__ import annotations

from ml.household import load_household
from ml.household.dataset import build_samples, shifted_test
from ml.household.generator import BOX_SIZES
from ml.household.oracle import annotate
from ml.household.stats import balance_problems

DOMAIN = load_household()


def test_shifted_scenes_follow_the_rules_but_not_the_benchmark_distribution() -> None:
    shifted = shifted_test(12, seed=3)
    assert len(shifted) == 12 * len(DOMAIN.tasks)
    assert {s.task for s in shifted} == set(DOMAIN.tasks)  # unseen tasks too
    for task in DOMAIN.tasks.values():
        labels = [s.choices for s in shifted if s.task == task.name]
        assert balance_problems(task, labels) == [], task.name
    for s in shifted:
        # The label is the oracle's: the spec's rules did not move.
        assert s.choices == annotate(DOMAIN.task(s.task), s.scene).choices
        assert 0.05 <= s.scene.agent[1] <= 0.45
    widest = {cls: w1 for cls, ((_, w1), _) in BOX_SIZES.items()}
    larger = sum(o.bbox[2] > widest[o.cls] for s in shifted for o in s.scene.objects)
    assert larger > len(shifted)  # most boxes are wider than any of the benchmark's
    train = build_samples(3, splits=["train"])["train"]
    assert sum(s.scene.agent[1] > 0.45 for s in train) > len(train) / 2


def test_the_shifted_set_is_deterministic_in_its_seed() -> None:
    first = [s.scene.to_dict() for s in shifted_test(10, seed=5)]
    assert first == [s.scene.to_dict() for s in shifted_test(10, seed=5)]
    assert first != [s.scene.to_dict() for s in shifted_test(10, seed=6)]
