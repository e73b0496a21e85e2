"""ml.review_ranking on a domain that is not the household: its facts come from the domain's
vocabulary and the task's AOG only, and the priority puts a disputed, novel sample first."""

from __future__ import annotations

from pathlib import Path

import pytest

from ml.domain.domain import load_domain
from ml.domain.scene import Scene
from ml.review_ranking import RANKINGS, Coverage, rank, relevant_classes, score_samples
from ml.samples import GeneratedSample

GARDEN = load_domain(Path(__file__).resolve().parent.parent / "benchmarks/domains/garden")


def scene(level: str) -> Scene:
    return Scene.from_dict(
        {
            "objects": [
                {"class": "watering_can", "bbox": [0.1, 0.5, 0.1, 0.1],
                 "attributes": {"level": level}},
                {"class": "rose", "bbox": [0.6, 0.4, 0.1, 0.1]},
            ]
        },
        GARDEN.vocabulary,
    )  # fmt: skip


def generated(level: str, uncertainty: float) -> GeneratedSample:
    aog = GARDEN.task("water_rose").aog
    choices = tuple(aog.parses()[0])
    return GeneratedSample(
        "water_rose", scene(level), choices, (), tuple(aog.plan(choices)), uncertainty
    )


def test_facts_and_reasons_come_from_the_garden_vocabulary() -> None:
    assert "watering_can" in relevant_classes(GARDEN, "water_rose")
    coverage = Coverage.of(GARDEN, [("water_rose", scene("empty"))] * 3)
    novel, certain = generated("full", 0.01), generated("empty", 0.30)
    scores = score_samples(GARDEN, [certain, novel], coverage)
    assert scores[1].coverage == 1.0 and scores[0].coverage == 0.0
    assert scores[1].reasons[0] == (
        "no annotation of water_rose has a watering_can with level full"
    )
    assert rank(scores, "priority") == [1, 0]
    assert rank(scores, "uncertainty") == [0, 1]
    # The student's other plan and a split committee add to the disagreement, with reasons.
    other = list(certain.plan[:-1])
    disputed = score_samples(
        GARDEN, [certain, novel], coverage, [other, None], [[(9,), novel.choices]]
    )
    assert disputed[0].disagreement == 2.0 and disputed[1].disagreement == 0.0
    assert any("1 of 1 AOG-LSTMs" in r for r in disputed[0].reasons)


def test_an_unknown_ranking_names_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="allowed: " + ", ".join(RANKINGS)):
        rank([], "loudest")
