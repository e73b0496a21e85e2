"""The household world rules (spec §3): preconditions refused with reasons, effects, goals."""

from __future__ import annotations

import pytest
from household_scenes import obj, scene

from ml.household.simulator import (
    PreconditionError,
    R,
    WorldState,
    execute,
    is_feasible,
    step,
)


def run(s, *steps: str) -> WorldState:
    state = WorldState.from_scene(s)
    for a in steps:
        state = step(state, a)
    return state


KITCHEN = scene(
    obj("cup", (0.5, 0.9), content="water"),
    obj("pot", (0.55, 0.85), content="water", temperature="cold"),
    obj("tea_box", (0.45, 0.85), content="tea", lid="closed"),
    obj("water_dispenser", (0.9, 0.2), content="water", power="off"),
    obj("bowl", (0.1, 0.2)),
    obj("teapot", (0.6, 0.95), content="tea"),
)


# -- refused steps -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("steps", "reason"),
    [
        (["grasp(bowl)"], "the bowl is not near the agent (distance 0.894 > R = 0.25)"),
        (["grasp(cup)", "grasp(pot)", "grasp(tea_box)"], "both hands are full (holding cup, pot)"),
        (["move_to(closet)"], "there is no closet in the scene"),
        (["grasp(cup)", "pour_into(bowl)"], "the bowl is not near the agent"),
        (["pour_away(water)"], "the cup is not held (holding nothing)"),
        (["place_back(pot)"], "the pot is not held"),
        (["grasp(cup)", "pour_into(cup)"], "no source to pour from"),
        (["heat(water_dispenser)"], "heat applies to pot, not water_dispenser"),
        (["open(cup)"], "the cup has no lid or door"),
        (["clean(board)"], "there is no board in the scene"),
        (["fly(cup)"], "unknown action 'fly'"),
        (["task_fail(task_fail)"], "task_fail is a whole plan of its own"),
        (["hold(cup)"], "the cup is not held"),
    ],
)
def test_step_refuses_a_broken_precondition_with_its_reason(steps, reason) -> None:
    with pytest.raises(PreconditionError) as info:
        run(KITCHEN, *steps)
    assert reason in str(info.value)
    assert str(info.value).startswith(steps[-1])


def test_turn_on_the_washing_machine_needs_its_door_closed() -> None:
    s = scene(obj("washing_machine", (0.5, 0.9), content="clothes", door="open"))
    with pytest.raises(PreconditionError, match="door is open; close it first"):
        run(s, "turn_on(washing_machine)")
    assert run(s, "close(washing_machine)", "turn_on(washing_machine)").machine_running


def test_put_into_needs_an_open_door_and_the_clothes_in_hand() -> None:
    s = scene(obj("closet", (0.5, 0.9)), obj("clothes", (0.55, 0.95)))
    with pytest.raises(PreconditionError, match="closet's door is closed"):
        run(s, "grasp(clothes)", "put_into(closet)")
    with pytest.raises(PreconditionError, match="the clothes is not held"):
        run(s, "open(closet)", "put_into(closet)")
    with pytest.raises(PreconditionError, match="put_into applies to washing_machine, closet"):
        run(s, "grasp(clothes)", "put_into(clothes)")
    done = run(s, "grasp(clothes)", "open(closet)", "put_into(closet)")
    assert done.attr("closet", "content") == "clothes" and "clothes" not in done.held


def test_pour_into_bowl_needs_water_in_the_cup_and_an_empty_bowl() -> None:
    near = scene(obj("cup", (0.5, 0.9)), obj("bowl", (0.55, 0.9), content="water"))
    with pytest.raises(PreconditionError, match="the cup holds no water"):
        run(near, "grasp(cup)", "pour_into(bowl)")
    full = scene(obj("cup", (0.5, 0.9), content="water"), obj("bowl", (0.55, 0.9), content="water"))
    with pytest.raises(PreconditionError, match="the bowl is not empty"):
        run(full, "grasp(cup)", "pour_into(bowl)")


def test_heat_needs_water_in_the_pot() -> None:
    s = scene(obj("pot", (0.5, 0.9), content="empty"))
    with pytest.raises(PreconditionError, match="the pot holds no water"):
        run(s, "heat(pot)")


def test_clean_needs_the_eraser_in_hand() -> None:
    s = scene(obj("board", (0.5, 0.9)), obj("eraser", (0.45, 0.95)))
    with pytest.raises(PreconditionError, match="the eraser is not held"):
        run(s, "clean(board)")
    assert run(s, "grasp(eraser)", "clean(board)").board_clean


# -- effects -------------------------------------------------------------------------------


def test_near_is_within_r_of_the_agent_or_held() -> None:
    s = scene(
        obj("cup", (0.5, 1.0 - R + 0.01)),
        obj("bowl", (0.5, 1.0 - R - 0.01)),
        obj("pot", (0.1, 0.1), content="water"),
    )
    state = WorldState.from_scene(s)
    assert state.near("cup") and not state.near("bowl")
    held = step(step(state, "grasp(cup)"), "move_to(pot)")
    assert held.near("cup") and held.distance("cup") > R  # carried along, far from its place
    assert not held.near("bowl")


def test_step_returns_a_new_state_and_leaves_the_old_one() -> None:
    before = WorldState.from_scene(KITCHEN)
    after = step(before, "move_to(bowl)")
    assert before.agent == (0.5, 1.0) and after.agent == (0.1, 0.2)
    opened = step(before, "open(tea_box)")
    assert before.attr("tea_box", "lid") == "closed" and opened.attr("tea_box", "lid") == "open"


def test_pot_water_is_hot_only_after_heating() -> None:
    cold = run(KITCHEN, "grasp(cup)", "grasp(pot)", "pour_into(cup)")
    assert cold.attr("cup", "content") == "water" and not cold.cup_water_hot
    hot = run(KITCHEN, "grasp(cup)", "heat(pot)", "grasp(pot)", "pour_into(cup)")
    assert hot.cup_water_hot


def test_dispenser_water_is_hot_iff_it_is_on() -> None:
    base = ("grasp(cup)", "pour_away(water)", "move_to(water_dispenser)")
    assert not run(KITCHEN, *base, "pour_into(cup)").cup_water_hot
    hot = run(KITCHEN, *base, "turn_on(water_dispenser)", "pour_into(cup)")
    assert hot.cup_water_hot and hot.attr("cup", "content") == "water"


def test_tea_box_gives_leaves_and_teapot_gives_tea() -> None:
    leaves = run(KITCHEN, "grasp(cup)", "pour_away(water)", "grasp(tea_box)", "pour_into(cup)")
    assert leaves.cup_tea_leaves and leaves.attr("cup", "content") == "empty"
    tea = run(KITCHEN, "grasp(cup)", "grasp(teapot)", "pour_into(cup)")
    assert tea.attr("cup", "content") == "tea"


def test_held_source_order_teapot_before_pot() -> None:
    # Holding a teapot with tea and a pot with water: the rule looks at the teapot first.
    s = scene(
        obj("cup", (0.5, 0.9)),
        obj("teapot", (0.55, 0.9), content="tea"),
        obj("pot", (0.45, 0.9), content="water"),
    )
    state = run(s, "grasp(teapot)", "grasp(pot)")
    with pytest.raises(PreconditionError, match="the cup is not held"):
        step(state, "pour_into(cup)")
    state = run(s, "grasp(cup)", "grasp(teapot)", "pour_into(cup)")
    assert state.attr("cup", "content") == "tea"


# -- whole plans ---------------------------------------------------------------------------

POUR_WATER = ["grasp(cup)", "pour_away(water)", "grasp(pot)", "pour_into(cup)"]


def test_execute_reports_success_and_the_failed_step() -> None:
    ok = execute("pour_water", KITCHEN, [*POUR_WATER, "place_back(pot)", "hold(cup)"])
    assert ok.success and ok.failed_step is None and ok.reason == ""
    bad = execute("pour_water", KITCHEN, ["grasp(cup)", "move_to(bowl)", "grasp(pot)"])
    assert not bad.success and bad.failed_step == 2
    assert bad.reason.startswith("step 3 grasp(pot): the pot is not near the agent")


def test_execute_checks_the_goal_at_the_end() -> None:
    out = execute("get_hot_water", KITCHEN, [*POUR_WATER, "place_back(pot)", "hold(cup)"])
    assert not out.success and out.failed_step is None
    assert out.reason == "goal of get_hot_water not reached: the cup's water is not hot"
    out = execute("make_tea", KITCHEN, [])
    assert "the cup is not held" in out.reason and "the cup has no tea leaves" in out.reason


def test_task_fail_succeeds_exactly_when_infeasible() -> None:
    assert is_feasible("pour_water", KITCHEN)
    out = execute("pour_water", KITCHEN, ["task_fail(task_fail)"])
    assert not out.success and "pour_water is feasible" in out.reason
    assert not is_feasible("clean_board", KITCHEN)
    assert execute("clean_board", KITCHEN, ["task_fail(task_fail)"]).success
    mixed = execute("clean_board", KITCHEN, ["grasp(cup)", "task_fail(task_fail)"])
    assert not mixed.success and mixed.failed_step == 1


def test_unknown_task_names_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="unknown task 'fly'; allowed: pour_cup_into_bowl"):
        execute("fly", KITCHEN, [])
    with pytest.raises(ValueError, match="unknown task 'fly'"):
        is_feasible("fly", KITCHEN)


def test_a_badly_written_step_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="action\\(object\\)"):
        execute("pour_water", KITCHEN, ["grasp cup"])
