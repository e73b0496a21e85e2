"""The synthetic annotator of spec §5: how a careful person chooses at each or-node.

`annotate(task, scene)` walks the task's or-nodes in parse order, simulating the plan so far
(§3), and decides each or-node from its structure — the oracle never reads node labels:

- the root, whose last branch is the task_fail leaf: the plan iff the task is feasible;
- Reach(X) = O{ move_to(X) | ε }: move iff X is not near now;
- EmptyCup = O{ pour_away(water) | ε }: pour away iff the cup holds water now;
- an optional step O{ open(X) | ε }, close, turn_on, heat: do it iff it is needed now;
- a choice between source sub-graphs (AddWater, AddHotWater): the usable source, the
  nearer one (to the agent, now) when both are usable.

It also returns the scene's margin: how far the closest call was from going the other way
(|distance - R| for each Reach, |d1 - d2| for two usable sources). A synthetic scene is kept
only if its margin is at least MIN_MARGIN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ml.domain.aog import AND, AOG, LEAF, AtomicAction
from ml.domain.domain import Task
from ml.domain.scene import Scene
from ml.domain.vocabulary import TASK_FAIL
from ml.household.simulator import R, WorldState, is_feasible, step

__all__ = ["MIN_MARGIN", "OracleLabel", "OracleError", "annotate", "is_feasible"]

MIN_MARGIN = 0.02

# An optional step O{ action(X) | ε } is taken iff the object is in this state now.
_NEEDED_WHEN = {
    "open": (("lid", "closed"), ("door", "closed")),
    "close": (("door", "open"), ("lid", "open")),
    "turn_on": (("power", "off"),),
    "heat": (("temperature", "cold"),),
}
# What makes a source sub-graph's object usable (§5): it holds water.
_SOURCE_USABLE = {"water_dispenser": ("content", "water"), "pot": ("content", "water")}


class OracleError(ValueError):
    """An or-node whose structure the oracle has no rule for (an edited or foreign AOG)."""


@dataclass(frozen=True)
class OracleLabel:
    choices: tuple[int, ...]
    plan: tuple[AtomicAction, ...]
    feasible: bool
    margin: float  # math.inf when no decision compared a distance

    @property
    def kept(self) -> bool:
        """Whether a synthetic scene with this label passes the margin rule."""
        return self.margin >= MIN_MARGIN


def _leaf(aog: AOG, index: int) -> AtomicAction | None:
    node = aog.nodes[index]
    return node.atomic if node.type == LEAF else None


def _is_empty(aog: AOG, index: int) -> bool:
    node = aog.nodes[index]
    return node.type == AND and not node.children


def _source_of(aog: AOG, branch: int) -> str | None:
    """The source object of a source sub-graph: the one object it handles besides the cup."""
    objects = {a.object for a in aog.leaves_under(branch)} - {"cup"}
    return objects.pop() if len(objects) == 1 and objects <= set(_SOURCE_USABLE) else None


class _Decider:
    def __init__(self, aog: AOG, task: str, scene: Scene) -> None:
        self.aog, self.task, self.scene = aog, task, scene
        self.margin = math.inf

    def decide(self, or_node: int, state: WorldState) -> int:
        aog = self.aog
        branches = aog.nodes[or_node].children
        label = aog.or_node_label(or_node)
        if len(branches) == 2 and _leaf(aog, branches[1]) is not None:
            if _leaf(aog, branches[1]).action == TASK_FAIL:  # type: ignore[union-attr]
                return 0 if is_feasible(self.task, self.scene) else 1
        if len(branches) == 2 and _is_empty(aog, branches[1]):
            atomic = _leaf(aog, branches[0])
            if atomic is not None:
                return 0 if self._step_needed(atomic, state) else 1
        sources = [_source_of(aog, b) for b in branches]
        if len(branches) == 2 and None not in sources and len(set(sources)) == 2:
            return self._nearer_usable_source(sources, state)  # type: ignore[arg-type]
        raise OracleError(
            f"task {self.task!r}: the oracle has no rule for or-node {label!r} "
            f"(node {or_node}); it knows task_fail roots, Reach(X), EmptyCup, optional "
            "open/close/turn_on/heat steps and choices between water sources"
        )

    def _step_needed(self, atomic: AtomicAction, state: WorldState) -> bool:
        obj = atomic.object
        if atomic.action == "move_to":
            if obj in state.held or not state.has(obj):
                return False
            distance = state.distance(obj)
            self.margin = min(self.margin, abs(distance - R))
            return distance > R
        if atomic.action == "pour_away":
            return state.attr("cup", "content") == "water"
        for key, value in _NEEDED_WHEN.get(atomic.action, ()):
            current = state.attr(obj, key)
            if current is not None:
                return current == value
        raise OracleError(
            f"task {self.task!r}: the oracle has no rule for the optional step {atomic}"
        )

    def _nearer_usable_source(self, sources: list[str], state: WorldState) -> int:
        usable = [
            i
            for i, s in enumerate(sources)
            if state.has(s) and state.attr(s, _SOURCE_USABLE[s][0]) == _SOURCE_USABLE[s][1]
        ]
        if len(usable) == 1:
            return usable[0]
        if not usable:
            # Only reached when feasibility said yes; a scene without a source cannot get here.
            raise OracleError(f"task {self.task!r}: no usable source among {sources}")
        d = [state.distance(s) for s in sources]
        self.margin = min(self.margin, abs(d[0] - d[1]))
        return 0 if d[0] <= d[1] else 1


def annotate(task: Task | AOG, scene: Scene) -> OracleLabel:
    """The oracle's choices for `task` in `scene`, the plan they yield, and the margin."""
    aog = task.aog if isinstance(task, Task) else task
    name = task.name if isinstance(task, Task) else aog.task
    decider = _Decider(aog, name, scene)
    state = WorldState.from_scene(scene)
    choices: list[int] = []
    done = 0  # plan steps already simulated
    while True:
        walk = aog.walk(choices)
        for atomic in walk.plan[done:]:
            if atomic.action != TASK_FAIL:
                # An oracle plan that breaks a rule would be a bug in the oracle or the graph.
                state = step(state, atomic)
        done = len(walk.plan)
        if walk.complete:
            break
        choices.append(decider.decide(walk.next_or_node, state))  # type: ignore[arg-type]
    feasible = all(a.action != TASK_FAIL for a in walk.plan)
    return OracleLabel(tuple(choices), walk.plan, feasible, decider.margin)
