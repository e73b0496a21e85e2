"""What each household task must reach (spec §3's goal table) and when it can be done at all
(spec §5's feasibility table)."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from ml.domain.scene import Scene

if TYPE_CHECKING:
    from ml.household.simulator import WorldState

# -- goals (§3) ----------------------------------------------------------------------------


def _cup_goal(content: str, *, hot: bool = False, leaves: bool = False) -> Callable:
    def unmet(s: WorldState) -> list[str]:
        out = []
        if "cup" not in s.held:
            out.append("the cup is not held")
        if s.attr("cup", "content") != content:
            out.append(f"the cup holds {s.attr('cup', 'content')}, not {content}")
        if hot and not s.cup_water_hot:
            out.append("the cup's water is not hot")
        if leaves and not s.cup_tea_leaves:
            out.append("the cup has no tea leaves")
        return out

    return unmet


def _bowl_water(s: WorldState) -> list[str]:
    return [] if s.attr("bowl", "content") == "water" else ["the bowl holds no water"]


def _board_clean(s: WorldState) -> list[str]:
    return [] if s.board_clean else ["the board is not clean"]


def _machine_washing(s: WorldState) -> list[str]:
    out = []
    if s.attr("washing_machine", "content") != "clothes":
        out.append("the washing_machine holds no clothes")
    if s.attr("washing_machine", "door") != "closed":
        out.append("the washing_machine's door is not closed")
    if not s.machine_running:
        out.append("the washing_machine is not running")
    return out


def _closet_clothes(s: WorldState) -> list[str]:
    out = []
    if s.attr("closet", "content") != "clothes":
        out.append("the closet holds no clothes")
    if s.attr("closet", "door") != "closed":
        out.append("the closet's door is not closed")
    return out


_TEA = _cup_goal("water", hot=True, leaves=True)
_HOT = _cup_goal("water", hot=True)
_WATER = _cup_goal("water")

# Task name -> the goal's unmet parts at a state (empty list: the goal holds). Spec §3.
GOALS: dict[str, Callable[[WorldState], list[str]]] = {
    "pour_cup_into_bowl": _bowl_water,
    "make_tea": _TEA,
    "make_tea_dispenser": _TEA,
    "make_tea_pot": _TEA,
    "clean_board": _board_clean,
    "get_hot_water": _HOT,
    "get_hot_water_pot": _HOT,
    "get_hot_water_dispenser": _HOT,
    "pour_water": _WATER,
    "pour_water_pot": _WATER,
    "pour_water_dispenser": _WATER,
    "pour_tea_teapot": _cup_goal("tea"),
    "wash_clothes_machine": _machine_washing,
    "wash_clothes_in_machine": _machine_washing,
    "put_clothes_closet": _closet_clothes,
}


# -- feasibility (spec §5) -------------------------------------------------------------------


def _with(scene: Scene, cls: str, **attrs: str) -> bool:
    obj = scene.get(cls)
    return obj is not None and all(obj.attributes.get(k) == v for k, v in attrs.items())


def _usable_dispenser(scene: Scene) -> bool:
    return _with(scene, "water_dispenser", content="water")


def _usable_pot(scene: Scene) -> bool:
    return _with(scene, "pot", content="water")


def _any_source(scene: Scene) -> bool:
    return _usable_dispenser(scene) or _usable_pot(scene)


def _tea(scene: Scene) -> bool:
    return _with(scene, "cup") and _with(scene, "tea_box", content="tea")


FEASIBLE: dict[str, Callable[[Scene], bool]] = {
    "pour_cup_into_bowl": lambda s: (
        _with(s, "cup", content="water") and _with(s, "bowl", content="empty")
    ),
    "make_tea": lambda s: _tea(s) and _any_source(s),
    "make_tea_dispenser": lambda s: _tea(s) and _usable_dispenser(s),
    "make_tea_pot": lambda s: _tea(s) and _usable_pot(s),
    "get_hot_water": lambda s: _with(s, "cup") and _any_source(s),
    "pour_water": lambda s: _with(s, "cup") and _any_source(s),
    "get_hot_water_pot": lambda s: _with(s, "cup") and _usable_pot(s),
    "pour_water_pot": lambda s: _with(s, "cup") and _usable_pot(s),
    "get_hot_water_dispenser": lambda s: _with(s, "cup") and _usable_dispenser(s),
    "pour_water_dispenser": lambda s: _with(s, "cup") and _usable_dispenser(s),
    "pour_tea_teapot": lambda s: _with(s, "cup") and _with(s, "teapot", content="tea"),
    "clean_board": lambda s: _with(s, "eraser") and _with(s, "board"),
    "wash_clothes_machine": lambda s: _with(s, "clothes") and _with(s, "washing_machine"),
    "wash_clothes_in_machine": lambda s: _with(s, "washing_machine", content="clothes"),
    "put_clothes_closet": lambda s: _with(s, "clothes") and _with(s, "closet"),
}


def is_feasible(task: str, scene: Scene) -> bool:
    """Whether every object the task's plan needs is in the scene and usable (spec §5)."""
    try:
        rule = FEASIBLE[task]
    except KeyError:
        raise ValueError(f"unknown task {task!r}; allowed: {', '.join(FEASIBLE)}") from None
    return rule(scene)
