"""The oracle annotator (spec §5) against plans written out by hand, and its properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from household_scenes import obj, scene
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracle_cases import CASES, FAIL

from ml.domain.aog import AOG, AtomicAction
from ml.domain.scene import Scene
from ml.household import load_household
from ml.household.generator import generate
from ml.household.oracle import MIN_MARGIN, OracleError, annotate
from ml.household.simulator import R, execute, is_feasible

DOMAIN = load_household()


@pytest.mark.parametrize(
    ("task", "s", "plan"), CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)]
)
def test_oracle_plan_equals_the_hand_written_plan(task: str, s: Scene, plan: list[str]) -> None:
    label = annotate(DOMAIN.task(task), s)
    assert [str(a) for a in label.plan] == plan
    assert label.feasible == (plan != FAIL) == is_feasible(task, s)
    assert DOMAIN.task(task).aog.plan(label.choices) == list(label.plan)
    assert execute(task, s, plan).success


def test_every_task_has_a_feasible_and_an_infeasible_hand_written_case() -> None:
    feasible = {t for t, _, p in CASES if p != FAIL}
    infeasible = {t for t, _, p in CASES if p == FAIL}
    assert feasible == infeasible == set(DOMAIN.task_names)


# -- the margin rule -----------------------------------------------------------------------


def test_margin_is_the_closest_reach_distance_to_r() -> None:
    s = scene(obj("cup", (0.5, 1.0 - R - 0.01)), obj("pot", (0.1, 0.1), content="water"))
    label = annotate(DOMAIN.task("pour_water_pot"), s)
    assert label.margin == pytest.approx(0.01) and not label.kept
    s = scene(obj("cup", (0.5, 1.0 - R - 0.05)), obj("pot", (0.1, 0.1), content="water"))
    label = annotate(DOMAIN.task("pour_water_pot"), s)
    assert label.margin == pytest.approx(0.05) and label.kept and MIN_MARGIN == 0.02


def test_margin_counts_two_usable_sources_at_almost_the_same_distance() -> None:
    # Agent at the cup; the pot 0.50 away, the dispenser 0.51: a borderline source choice.
    s = scene(
        obj("cup", (0.5, 0.9)),
        obj("pot", (0.5, 0.4), content="water"),
        obj("water_dispenser", (0.5, 0.39), content="water"),
    )
    label = annotate(DOMAIN.task("pour_water"), s)
    assert label.plan[1] == AtomicAction("move_to", "pot")
    assert label.margin == pytest.approx(0.01) and not label.kept
    # With the dispenser empty there is no comparison: only the Reach distances count.
    s = scene(
        obj("cup", (0.5, 0.9)),
        obj("pot", (0.5, 0.4), content="water"),
        obj("water_dispenser", (0.5, 0.39)),
    )
    assert annotate(DOMAIN.task("pour_water"), s).margin > 0.05


def test_infeasible_scenes_have_no_margin_to_keep() -> None:
    label = annotate(DOMAIN.task("clean_board"), scene(obj("cup", (0.5, 0.9))))
    assert label.choices == (1,) and math.isinf(label.margin) and label.kept


# -- structure, not labels ----------------------------------------------------------------


def _without_labels(aog: AOG) -> AOG:
    data = aog.to_dict()
    for node in data["nodes"]:
        node.pop("label", None)
    return AOG.from_dict(data, DOMAIN.vocabulary, task=aog.task)


def test_the_oracle_reads_the_graph_structure_not_node_labels() -> None:
    for task, s, _ in CASES:
        aog = DOMAIN.task(task).aog
        assert annotate(_without_labels(aog), s).choices == annotate(DOMAIN.task(task), s).choices


def test_an_or_node_without_a_rule_is_a_clear_error() -> None:
    data = {
        "nodes": [
            {"id": "root", "type": "or", "children": ["a", "b"]},
            {"id": "a", "type": "leaf", "action": "grasp", "object": "cup"},
            {"id": "b", "type": "leaf", "action": "grasp", "object": "pot"},
        ]
    }
    aog = AOG.from_dict(data, DOMAIN.vocabulary, task="pour_water")
    with pytest.raises(OracleError, match="no rule for or-node 'root'"):
        annotate(aog, scene(obj("cup", (0.5, 0.9))))


# -- properties ----------------------------------------------------------------------------

TASKS = st.sampled_from(DOMAIN.task_names)


@st.composite
def arbitrary_scenes(draw: st.DrawFn) -> Scene:
    """Any valid scene: a random subset of classes, random states, boxes and agent."""
    objects = []
    for cls in draw(st.sets(st.sampled_from(DOMAIN.vocabulary.class_names), max_size=11)):
        w = draw(st.floats(0.02, 0.3))
        h = draw(st.floats(0.02, 0.3))
        x = draw(st.floats(0.0, 1.0 - w))
        y = draw(st.floats(0.0, 1.0 - h))
        attributes = {
            spec.name: draw(st.sampled_from(spec.values))
            for spec in DOMAIN.vocabulary.attributes_of(cls)
        }
        objects.append({"class": cls, "bbox": [x, y, w, h], "attributes": attributes})
    agent = {"x": draw(st.floats(0.0, 1.0)), "y": draw(st.floats(0.0, 1.0))}
    return Scene.from_dict({"objects": objects, "agent": agent}, DOMAIN.vocabulary)


def _some_parse_succeeds(task: str, s: Scene) -> bool:
    plans = DOMAIN.task(task).aog.parse_plans()
    return any(execute(task, s, p).success for p in plans if p[0].action != "task_fail")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(task=TASKS, s=arbitrary_scenes())
def test_oracle_plan_succeeds_in_any_scene(task: str, s: Scene) -> None:
    label = annotate(DOMAIN.task(task), s)
    outcome = execute(task, s, label.plan)
    assert outcome.success, outcome.reason
    assert label.feasible == is_feasible(task, s)
    # Feasible (§5) implies that some parse of the task's graph reaches the goal (the
    # oracle's). Not the converse in every scene: pour_into takes whatever source is held or
    # near (§3), so a parse can succeed through a source its task does not name (an empty
    # pot held beside a full dispenser, test below) where §5 calls the task infeasible.
    if label.feasible:
        assert _some_parse_succeeds(task, s)


def test_a_parse_can_succeed_through_a_source_its_task_does_not_name() -> None:
    # get_hot_water_pot needs a pot with water (§5); its pot branch pours from the dispenser
    # next to the empty pot. The oracle says task_fail, as §5 does.
    s = Scene.from_dict(
        {
            "objects": [
                {"class": "cup", "bbox": [0.0, 0.0, 0.2, 0.2]},
                {"class": "pot", "bbox": [0.0, 0.0, 0.25, 0.25],
                 "attributes": {"content": "empty", "temperature": "cold"}},
                {"class": "water_dispenser", "bbox": [0.0, 0.0, 0.25, 0.25],
                 "attributes": {"content": "water", "power": "on"}},
            ],
            "agent": {"x": 0.0, "y": 0.0},
        },
        DOMAIN.vocabulary,
    )  # fmt: skip
    assert not is_feasible("get_hot_water_pot", s)
    assert annotate(DOMAIN.task("get_hot_water_pot"), s).plan[0].action == "task_fail"
    assert _some_parse_succeeds("get_hot_water_pot", s)


@settings(max_examples=100, deadline=None)
@given(task=TASKS, seed=st.integers(0, 2**32 - 1), feasible=st.booleans())
def test_oracle_plan_of_a_generated_scene_succeeds_and_round_trips(
    task: str, seed: int, feasible: bool
) -> None:
    aog = DOMAIN.task(task).aog
    s, label = generate(DOMAIN.task(task), np.random.default_rng(seed), feasible=feasible)
    assert execute(task, s, label.plan).success
    assert label.feasible == feasible and label.margin >= MIN_MARGIN
    assert aog.choices_for_plan(label.plan) == list(label.choices)
    assert aog.plan(aog.choices_for_plan(label.plan)) == list(label.plan)
