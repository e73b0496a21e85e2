"""ml.review_ranking on a domain that is not the household: its facts and decisions come from
the domain's vocabulary and the task's AOG only, and the priority puts a confident label the
annotations do not support before a merely uncertain one."""

from __future__ import annotations

from pathlib import Path

import pytest

from ml.domain.domain import load_domain
from ml.domain.scene import Scene
from ml.review_coverage import Coverage, relevant_classes
from ml.review_ranking import RANKINGS, rank, score_samples
from ml.samples import GeneratedSample

GARDEN = load_domain(Path(__file__).resolve().parent.parent / "benchmarks/domains/garden")
FIRST = tuple(GARDEN.task("water_rose").aog.parses()[0])


def scene(level: str, valve: str = "closed", supply: str = "on") -> Scene:
    return Scene.from_dict(
        {
            "objects": [
                {"class": "watering_can", "bbox": [0.1, 0.5, 0.1, 0.1],
                 "attributes": {"level": level}},
                {"class": "tap", "bbox": [0.4, 0.5, 0.1, 0.1],
                 "attributes": {"valve": valve, "supply": supply}},
                {"class": "rose", "bbox": [0.6, 0.4, 0.1, 0.1]},
            ]
        },
        GARDEN.vocabulary,
    )  # fmt: skip


def generated(
    where: Scene, uncertainty: float, doubt: float = 0.0, task: str = "water_rose"
) -> GeneratedSample:
    """The first parse, each or-node's chosen branch with probability 1 - doubt."""
    aog = GARDEN.task(task).aog
    choices = tuple(aog.parses()[0])
    walk = aog.walk(choices).or_nodes
    dists = tuple(
        tuple(1.0 - doubt if b == c else doubt / (aog.n_branches(x) - 1)
              for b in range(aog.n_branches(x)))
        for x, c in zip(walk, choices, strict=True)
    )  # fmt: skip
    return GeneratedSample(task, where, choices, dists, tuple(aog.plan(choices)), uncertainty)


def annotations(*scenes: Scene) -> Coverage:
    return Coverage.of(GARDEN, [("water_rose", s, FIRST) for s in scenes])


def test_a_plan_that_uses_an_object_in_a_state_no_annotation_shows_comes_first() -> None:
    assert "watering_can" in relevant_classes(GARDEN, "water_rose")
    coverage = annotations(*[scene("empty")] * 3)
    novel, certain = generated(scene("full"), 0.01), generated(scene("empty"), 0.30, 0.3)
    scores = score_samples(GARDEN, [certain, novel], coverage)
    assert scores[1].coverage == 1.0 and scores[0].coverage == 0.0
    assert scores[1].reasons[0] == (
        "the plan uses the watering_can, but no annotation of water_rose has a watering_can "
        "with level full"
    )
    assert rank(scores, "priority") == [1, 0]
    assert rank(scores, "uncertainty") == [0, 1]
    # The student's other plan and a split committee add to the disagreement, with reasons;
    # only the committee counts in the priority (the student's mistakes are its own).
    other = list(certain.plan[:-1])
    disputed = score_samples(
        GARDEN, [certain, novel], coverage, [other, None], [[(9,), novel.choices]]
    )
    assert disputed[0].disagreement == 2.0 and disputed[1].disagreement == 0.0
    assert any("1 of 1 AOG-LSTMs trained on the same annotations" in r for r in disputed[0].reasons)
    alone = score_samples(GARDEN, [certain], coverage, [other])
    assert alone[0].priority == scores[0].priority
    assert disputed[0].priority == pytest.approx(scores[0].priority + 1.0)


def test_a_decision_no_annotation_made_in_that_state_outranks_a_doubtful_annotated_one() -> None:
    # Every single fact is annotated, but never the open valve with the supply on: the
    # or-nodes that decide about the tap never saw that state.
    coverage = annotations(scene("empty", "closed", "on"), scene("empty", "open", "off"))
    new = generated(scene("empty", "open", "on"), 0.02, doubt=0.05)
    known = generated(scene("empty", "closed", "on"), 0.40, doubt=0.30)
    scores = score_samples(GARDEN, [known, new], coverage)
    assert scores[0].novelty == 0.0 and scores[1].novelty == pytest.approx(0.05, abs=0.01)
    # The decisions that look at the tap (the root's among them) are new; the reason names
    # the first.
    assert (
        scores[1]
        .reasons[1]
        .startswith(
            "no annotation of water_rose decides Task in this state (the nearest differs in: a tap"
        )
    )
    assert rank(scores, "priority") == [1, 0]
    assert rank(scores, "uncertainty") == [0, 1]


def test_a_task_nobody_annotated_is_compared_with_the_tasks_that_share_its_or_nodes() -> None:
    coverage = annotations(scene("empty"))
    unseen = generated(scene("empty"), 0.1, doubt=0.2, task="water_rose_well")
    [score] = score_samples(GARDEN, [unseen], coverage)
    # Its root decides another plan than any annotated root; its Go(watering_can) or-node is
    # water_rose's, in a state water_rose's annotation shows.
    assert "no annotation of any task decides Task" in score.reasons
    new = {d.label for d, _ in coverage.new_decisions(GARDEN, unseen.task, unseen.scene,
                                                       unseen.choices)}  # fmt: skip
    assert "Task" in new and "Go(watering_can)" not in new
    assert score.novelty == pytest.approx(0.2, abs=0.01)


def test_an_unknown_ranking_names_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="allowed: " + ", ".join(RANKINGS)):
        rank([], "loudest")
