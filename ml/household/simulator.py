"""The household world simulator (spec §3): world state, action rules and task goals.

`step(state, atomic)` applies one atomic action or raises `PreconditionError` saying which
precondition failed; `execute(task, scene, plan)` runs a whole plan and checks the task's
goal. A plan succeeds when every step's precondition holds in turn and the goal holds at the
end; the plan `[task_fail(task_fail)]` succeeds exactly when the task is infeasible (§5).

    from ml.household.simulator import execute
    execute("pour_water", scene, ["move_to(cup)", "grasp(cup)", ...]).success
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from ml.domain.aog import AtomicAction
from ml.domain.scene import Scene
from ml.domain.vocabulary import TASK_FAIL
from ml.household.goals import GOALS, is_feasible

# near(X): X is held, or X's center lies within R of the agent (normalized image units).
R = 0.25
MAX_HELD = 2  # two hands

# Objects that hold a source of liquid for pour_into(cup), in the order the rule looks.
_HELD_SOURCES = (("teapot", "tea"), ("pot", "water"), ("tea_box", "tea"))
_CONTAINERS_FOR_CLOTHES = ("washing_machine", "closet")


class PreconditionError(ValueError):
    """An atomic action whose precondition does not hold; the message says which and why."""

    def __init__(self, atomic: AtomicAction, reason: str) -> None:
        self.atomic, self.reason = atomic, reason
        super().__init__(f"{atomic}: {reason}")


@dataclass(frozen=True)
class WorldState:
    """The world between two steps. Treated as immutable: `step` returns a new state."""

    agent: tuple[float, float]
    held: frozenset[str]
    # Object class -> its attributes now (initial states from the scene, then effects).
    attributes: dict[str, dict[str, str]] = field(hash=False)
    # Object class -> its center; objects never move (place_back puts them back there).
    centers: dict[str, tuple[float, float]] = field(hash=False)
    # Derived facts the scene schema has no attribute for.
    cup_tea_leaves: bool = False
    cup_water_hot: bool = False
    board_clean: bool = False
    machine_running: bool = False

    @classmethod
    def from_scene(cls, scene: Scene) -> WorldState:
        return cls(
            agent=tuple(scene.agent),  # type: ignore[arg-type]
            held=frozenset(),
            attributes={o.cls: dict(o.attributes) for o in scene.objects},
            centers={o.cls: o.center for o in scene.objects},
        )

    def has(self, obj: str) -> bool:
        return obj in self.centers

    def attr(self, obj: str, key: str) -> str | None:
        return self.attributes.get(obj, {}).get(key)

    def distance(self, obj: str) -> float:
        cx, cy = self.centers[obj]
        return math.hypot(cx - self.agent[0], cy - self.agent[1])

    def near(self, obj: str) -> bool:
        return obj in self.held or (self.has(obj) and self.distance(obj) <= R)

    def _with_attr(self, obj: str, key: str, value: str) -> WorldState:
        attributes = dict(self.attributes)
        attributes[obj] = {**attributes.get(obj, {}), key: value}
        return replace(self, attributes=attributes)


def _require_present(state: WorldState, atomic: AtomicAction) -> None:
    if not state.has(atomic.object):
        present = ", ".join(sorted(state.centers)) or "none"
        raise PreconditionError(atomic, f"there is no {atomic.object} in the scene ({present})")


def _require_near(state: WorldState, atomic: AtomicAction) -> None:
    _require_present(state, atomic)
    if not state.near(atomic.object):
        raise PreconditionError(
            atomic,
            f"the {atomic.object} is not near the agent (distance "
            f"{state.distance(atomic.object):.3f} > R = {R}); move_to({atomic.object}) first",
        )


def _require_held(state: WorldState, atomic: AtomicAction, obj: str | None = None) -> None:
    obj = obj or atomic.object
    if obj not in state.held:
        holding = ", ".join(sorted(state.held)) or "nothing"
        raise PreconditionError(atomic, f"the {obj} is not held (holding {holding})")


def _require_object(atomic: AtomicAction, allowed: Sequence[str]) -> None:
    if atomic.object not in allowed:
        raise PreconditionError(
            atomic,
            f"{atomic.action} applies to {', '.join(allowed)}, not {atomic.object}",
        )


def _move_to(state: WorldState, a: AtomicAction) -> WorldState:
    _require_present(state, a)
    return replace(state, agent=state.centers[a.object])


def _grasp(state: WorldState, a: AtomicAction) -> WorldState:
    _require_near(state, a)
    if len(state.held) >= MAX_HELD and a.object not in state.held:
        holding = ", ".join(sorted(state.held))
        raise PreconditionError(a, f"both hands are full (holding {holding})")
    return replace(state, held=state.held | {a.object})


def _place_back(state: WorldState, a: AtomicAction) -> WorldState:
    _require_held(state, a)
    return replace(state, held=state.held - {a.object})


def _pour_into(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, ("cup", "bowl"))
    _require_held(state, a, "cup")
    if a.object == "bowl":
        _require_near(state, a)
        if state.attr("cup", "content") != "water":
            raise PreconditionError(a, "the cup holds no water")
        if state.attr("bowl", "content") != "empty":
            content = state.attr("bowl", "content")
            raise PreconditionError(a, f"the bowl is not empty (it holds {content})")
        return replace(
            state._with_attr("bowl", "content", "water")._with_attr("cup", "content", "empty"),
            cup_water_hot=False,
        )
    for source, liquid in _HELD_SOURCES:
        if source in state.held and state.attr(source, "content") == liquid:
            if source == "teapot":
                return replace(state._with_attr("cup", "content", "tea"), cup_water_hot=False)
            if source == "pot":
                hot = state.attr("pot", "temperature") == "hot"
                return replace(state._with_attr("cup", "content", "water"), cup_water_hot=hot)
            return replace(state, cup_tea_leaves=True)
    dispenser = "water_dispenser"
    if state.near(dispenser) and state.attr(dispenser, "content") == "water":
        hot = state.attr(dispenser, "power") == "on"
        return replace(state._with_attr("cup", "content", "water"), cup_water_hot=hot)
    raise PreconditionError(
        a,
        "no source to pour from: hold a teapot with tea, a pot with water or a tea_box with "
        "tea, or stand near a water_dispenser with water",
    )


def _pour_away(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, ("water",))
    _require_held(state, a, "cup")
    # Pouring the water away leaves any tea leaves in the cup: only the liquid goes.
    return replace(state._with_attr("cup", "content", "empty"), cup_water_hot=False)


def _closable_key(state: WorldState, a: AtomicAction) -> str:
    for key in ("door", "lid"):
        if state.attr(a.object, key) is not None:
            return key
    raise PreconditionError(a, f"the {a.object} has no lid or door")


def _open(state: WorldState, a: AtomicAction) -> WorldState:
    _require_near(state, a)
    return state._with_attr(a.object, _closable_key(state, a), "open")


def _close(state: WorldState, a: AtomicAction) -> WorldState:
    _require_near(state, a)
    return state._with_attr(a.object, _closable_key(state, a), "closed")


def _heat(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, ("pot",))
    _require_near(state, a)
    if state.attr("pot", "content") != "water":
        raise PreconditionError(a, "the pot holds no water")
    return state._with_attr("pot", "temperature", "hot")


def _turn_on(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, ("water_dispenser", "washing_machine"))
    _require_near(state, a)
    if a.object == "water_dispenser":
        return state._with_attr(a.object, "power", "on")
    if state.attr(a.object, "door") != "closed":
        raise PreconditionError(a, "the washing_machine's door is open; close it first")
    return replace(state, machine_running=True)


def _clean(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, ("board",))
    _require_near(state, a)
    _require_held(state, a, "eraser")
    return replace(state, board_clean=True)


def _put_into(state: WorldState, a: AtomicAction) -> WorldState:
    _require_object(a, _CONTAINERS_FOR_CLOTHES)
    _require_near(state, a)
    if state.attr(a.object, "door") != "open":
        raise PreconditionError(a, f"the {a.object}'s door is closed; open it first")
    _require_held(state, a, "clothes")
    return replace(state._with_attr(a.object, "content", "clothes"), held=state.held - {"clothes"})


def _hold(state: WorldState, a: AtomicAction) -> WorldState:
    _require_held(state, a)
    return state


RULES: dict[str, Callable[[WorldState, AtomicAction], WorldState]] = {
    "move_to": _move_to,
    "grasp": _grasp,
    "place_back": _place_back,
    "pour_into": _pour_into,
    "pour_away": _pour_away,
    "open": _open,
    "close": _close,
    "heat": _heat,
    "turn_on": _turn_on,
    "clean": _clean,
    "put_into": _put_into,
    "hold": _hold,
}


def as_atomic(step: AtomicAction | str) -> AtomicAction:
    return step if isinstance(step, AtomicAction) else AtomicAction.parse(step)


def step(state: WorldState, atomic: AtomicAction | str) -> WorldState:
    """Apply one atomic action; PreconditionError (a ValueError) when it cannot be done."""
    atomic = as_atomic(atomic)
    if atomic.action == TASK_FAIL:
        raise PreconditionError(atomic, "task_fail is a whole plan of its own, not a step")
    rule = RULES.get(atomic.action)
    if rule is None:
        raise PreconditionError(
            atomic, f"unknown action {atomic.action!r}; allowed: {', '.join(RULES)}"
        )
    return rule(state, atomic)


# -- whole plans -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Outcome:
    """The result of executing a plan. `failed_step` is the 0-based index of the step whose
    precondition failed (None when every step ran; then `reason` says what of the goal is
    unmet, or is empty on success)."""

    success: bool
    failed_step: int | None = None
    reason: str = ""


def _goal(task: str) -> Callable[[WorldState], list[str]]:
    try:
        return GOALS[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(GOALS)}") from None


def execute(task: str, scene: Scene, plan: Sequence[AtomicAction | str]) -> Outcome:
    """Run `plan` from the scene's initial state and check the task's goal (spec §3)."""
    goal = _goal(task)
    steps = [as_atomic(s) for s in plan]
    fail_at = [i for i, a in enumerate(steps) if a.action == TASK_FAIL]
    if fail_at:
        if len(steps) != 1:
            return Outcome(
                False, fail_at[0], f"step {fail_at[0] + 1}: task_fail must be the whole plan"
            )
        if is_feasible(task, scene):
            return Outcome(False, 0, f"task_fail, but {task} is feasible in this scene")
        return Outcome(True)
    state = WorldState.from_scene(scene)
    for i, atomic in enumerate(steps):
        try:
            state = step(state, atomic)
        except PreconditionError as exc:
            return Outcome(False, i, f"step {i + 1} {exc}")
    unmet = goal(state)
    if unmet:
        return Outcome(False, None, f"goal of {task} not reached: {'; '.join(unmet)}")
    return Outcome(True)
