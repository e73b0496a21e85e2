"""The knowledge and-or graph (AOG) of a task, and the parse operations on it.

An and-node orders its children in time, an or-node chooses one branch, a leaf is an atomic
action `action(object)`. Nodes are numbered in depth-first pre-order (root = 0), the numbering
the paper's encoding uses. Choices are branch indices, one per visited or-node, in depth-first
left-to-right order, visiting or-nodes only inside chosen branches; their plan is the leaves
in that order.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ml.domain.errors import ChoiceError, DomainError, PlanError
from ml.domain.vocabulary import TASK_FAIL, Vocabulary

AND, OR, LEAF = "and", "or", "leaf"
NODE_TYPES = (AND, OR, LEAF)
# Enumerating parses is exponential in the number of or-nodes; real task graphs are small,
# and a graph past this bound is a modelling error worth a message rather than a hang.
MAX_PARSES = 200_000


@dataclass(frozen=True, order=True)
class AtomicAction:
    action: str
    object: str

    def __str__(self) -> str:
        return f"{self.action}({self.object})"

    @classmethod
    def parse(cls, text: str) -> AtomicAction:
        text = text.strip()
        if not (text.endswith(")") and "(" in text):
            raise ValueError(f"an atomic action is written action(object), got {text!r}")
        action, obj = text[:-1].split("(", 1)
        if not action or not obj or "(" in obj:
            raise ValueError(f"an atomic action is written action(object), got {text!r}")
        return cls(action.strip(), obj.strip())


TASK_FAIL_ACTION = AtomicAction(TASK_FAIL, TASK_FAIL)


@dataclass(frozen=True)
class Node:
    index: int
    id: str
    type: str
    children: tuple[int, ...] = ()
    atomic: AtomicAction | None = None
    label: str = ""


@dataclass(frozen=True)
class Walk:
    """Where a (prefix of a) choice list leads."""

    or_nodes: tuple[int, ...]  # the or-nodes decided, in order
    next_or_node: int | None  # the or-node to decide next; None when the parse is complete
    plan: tuple[AtomicAction, ...]  # the leaves reached before next_or_node

    @property
    def complete(self) -> bool:
        return self.next_or_node is None


class AOG:
    """An AOG whose nodes are numbered in depth-first pre-order."""

    def __init__(self, nodes: Sequence[Node], task: str = "") -> None:
        self.task = task
        self.nodes: tuple[Node, ...] = tuple(nodes)
        n = len(self.nodes)
        # Pre-order numbering makes a subtree one contiguous range [i, end[i]): pruning a
        # branch is one slice assignment.
        end = list(range(1, n + 1))
        for node in reversed(self.nodes):
            if node.children:
                end[node.index] = end[node.children[-1]]
        self.subtree_end: tuple[int, ...] = tuple(end)
        self.or_node_indices = tuple(x.index for x in self.nodes if x.type == OR)

    # -- structure -----------------------------------------------------------------------

    def __len__(self) -> int:
        return len(self.nodes)

    def n_branches(self, or_node: int) -> int:
        return len(self.nodes[or_node].children)

    def or_node_label(self, or_node: int) -> str:
        node = self.nodes[or_node]
        return node.label or node.id

    def leaves(self) -> list[AtomicAction]:
        return [x.atomic for x in self.nodes if x.atomic is not None]

    def leaves_under(self, index: int) -> list[AtomicAction]:
        nodes = self.nodes[index : self.subtree_end[index]]
        return [x.atomic for x in nodes if x.atomic is not None]

    # -- parsing -------------------------------------------------------------------------

    def walk(self, choices: Sequence[int]) -> Walk:
        """Follow `choices` (possibly a prefix) depth-first, left to right."""
        stack = [0]
        or_nodes: list[int] = []
        plan: list[AtomicAction] = []
        k = 0
        while stack:
            node = self.nodes[stack.pop()]
            if node.type == LEAF:
                plan.append(node.atomic)  # type: ignore[arg-type]
            elif node.type == AND:
                stack.extend(reversed(node.children))
            else:
                if k == len(choices):
                    return Walk(tuple(or_nodes), node.index, tuple(plan))
                choice = choices[k]
                if not isinstance(choice, int | np.integer) or not (
                    0 <= choice < len(node.children)
                ):
                    label = self.or_node_label(node.index)
                    raise ChoiceError(
                        f"task {self.task!r}: choice {k} at or-node {label!r} is {choice!r}; "
                        f"allowed: 0..{len(node.children) - 1}"
                    )
                or_nodes.append(node.index)
                stack.append(node.children[int(choice)])
                k += 1
        if k < len(choices):
            raise ChoiceError(
                f"task {self.task!r}: {len(choices)} choices given but the parse is complete "
                f"after {k}"
            )
        return Walk(tuple(or_nodes), None, tuple(plan))

    def validate_choices(self, choices: Sequence[int]) -> None:
        """Raise ChoiceError unless `choices` is a complete parse."""
        walk = self.walk(choices)
        if not walk.complete:
            raise ChoiceError(
                f"task {self.task!r}: the parse is incomplete after {len(choices)} choices; "
                f"or-node {self.or_node_label(walk.next_or_node)!r} needs a choice in "
                f"0..{self.n_branches(walk.next_or_node) - 1}"
            )

    def plan(self, choices: Sequence[int]) -> list[AtomicAction]:
        self.validate_choices(choices)
        return list(self.walk(choices).plan)

    def kept_mask(self, choices: Sequence[int]) -> np.ndarray:
        """Nodes that the choices made so far do not prune (undecided or-nodes keep all)."""
        walk = self.walk(choices)
        kept = np.ones(len(self.nodes), dtype=bool)
        for or_node, choice in zip(walk.or_nodes, choices, strict=False):
            for b, child in enumerate(self.nodes[or_node].children):
                if b != choice:
                    kept[child : self.subtree_end[child]] = False
        return kept

    # -- enumeration ---------------------------------------------------------------------

    @functools.cached_property
    def _parses(self) -> tuple[tuple[tuple[int, ...], tuple[AtomicAction, ...]], ...]:
        return tuple(self._enumerate(0))

    def _enumerate(self, index: int) -> list[tuple[tuple[int, ...], tuple[AtomicAction, ...]]]:
        node = self.nodes[index]
        if node.type == LEAF:
            return [((), (node.atomic,))]  # type: ignore[list-item]
        if node.type == OR:
            out = []
            for b, child in enumerate(node.children):
                out.extend(((b, *c), p) for c, p in self._enumerate(child))
            return out
        parts = [self._enumerate(child) for child in node.children]
        total = 1
        for part in parts:
            total *= len(part)
        if total > MAX_PARSES:
            raise DomainError(f"more than {MAX_PARSES} parses", path=f"{self.task}/{node.id}")
        out = []
        for combo in itertools.product(*parts):
            choices = tuple(c for cs, _ in combo for c in cs)
            plan = tuple(a for _, ps in combo for a in ps)
            out.append((choices, plan))
        return out

    def parses(self) -> list[list[int]]:
        """Every complete choice list, lower branches first."""
        return [list(c) for c, _ in self._parses]

    def parse_plans(self) -> list[tuple[AtomicAction, ...]]:
        return [p for _, p in self._parses]

    @functools.cached_property
    def _choices_by_plan(self) -> dict[tuple[AtomicAction, ...], tuple[int, ...]]:
        # The first parse in enumeration order wins when two parses yield the same plan.
        by_plan: dict[tuple[AtomicAction, ...], tuple[int, ...]] = {}
        for choices, plan in self._parses:
            by_plan.setdefault(plan, choices)
        return by_plan

    def choices_for_plan(self, plan: Sequence[AtomicAction | str]) -> list[int]:
        """The choices whose plan is `plan`, or PlanError naming where it leaves the grammar.

        Linear in the plan's length: a plan is looked up whole, and where it fails it is
        compared with each parse only as far as that parse goes (a plan of any length costs no
        more than the AOG's parses to refuse).
        """
        steps = tuple(self._step(i, a) for i, a in enumerate(plan))
        found = self._choices_by_plan.get(steps)
        if found is not None:
            return list(found)
        # Say where the plan leaves the grammar: the longest prefix some parse shares.
        shared = [(_shared_prefix(parse_plan, steps), parse_plan) for parse_plan in self._plans]
        k = max(length for length, _ in shared)
        allowed = {p[k] if len(p) > k else None for length, p in shared if length == k}
        names = sorted(str(a) for a in allowed if a is not None)
        if k == len(steps):
            raise PlanError(
                f"task {self.task!r}: the plan ends after {k} steps but is not complete; "
                f"next would be one of: {', '.join(names)}"
            )
        ending = " or the end of the plan" if None in allowed else ""
        raise PlanError(
            f"task {self.task!r}: step {k + 1} {str(steps[k])!r} is not allowed here; "
            f"allowed: {', '.join(names)}{ending}"
        )

    def _step(self, index: int, step: AtomicAction | str) -> AtomicAction:
        if isinstance(step, AtomicAction):
            return step
        try:
            return AtomicAction.parse(step)
        except ValueError as exc:
            raise PlanError(f"task {self.task!r}: step {index + 1}: {exc}") from None

    @functools.cached_property
    def _plans(self) -> tuple[tuple[AtomicAction, ...], ...]:
        return tuple(p for _, p in self._parses)

    def next_actions(self, prefix: Sequence[AtomicAction]) -> set[AtomicAction | None]:
        """Atomic actions that keep `prefix` a prefix of some parse's plan; None = may stop."""
        prefix = tuple(prefix)
        k = len(prefix)
        out: set[AtomicAction | None] = set()
        for plan in self.parse_plans():
            if plan[:k] == prefix:
                out.add(plan[k] if len(plan) > k else None)
        return out

    # -- (de)serialisation ---------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The storage form: nodes by id, children by id, pre-order."""
        nodes = []
        for x in self.nodes:
            item: dict[str, Any] = {"id": x.id, "type": x.type}
            if x.type == LEAF:
                item["action"], item["object"] = x.atomic.action, x.atomic.object  # type: ignore[union-attr]
            else:
                item["children"] = [self.nodes[c].id for c in x.children]
            if x.label:
                item["label"] = x.label
            nodes.append(item)
        return {"root": self.nodes[0].id, "nodes": nodes}

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], vocabulary: Vocabulary, *, task: str = "", file: str = ""
    ) -> AOG:
        """Validate the storage form: ids unique, children known, a tree, no cycle."""
        where = task or "aog"
        raw = data.get("nodes")
        if not isinstance(raw, list) or not raw:
            raise DomainError("an AOG needs a non-empty list 'nodes'", file=file, path=where)
        by_id: dict[str, dict[str, Any]] = {}
        for i, item in enumerate(raw):
            node_id = item.get("id") if isinstance(item, dict) else None
            if not isinstance(node_id, str) or not node_id:
                raise DomainError("a node needs a string 'id'", file=file, path=f"{where}/#{i}")
            if node_id in by_id:
                raise DomainError(f"duplicate node id {node_id!r}", file=file, path=where)
            by_id[node_id] = item
        root = data.get("root", raw[0]["id"])
        if root not in by_id:
            raise DomainError(f"root {root!r} is not a node id", file=file, path=where)

        specs: list[tuple[str, str, list[str], AtomicAction | None, str]] = []
        index_of: dict[str, int] = {}
        on_path: set[str] = set()

        def visit(node_id: str, path: str) -> int:
            if node_id in on_path:
                raise DomainError(f"cycle: {node_id!r} is its own ancestor", file=file, path=path)
            if node_id in index_of:
                raise DomainError(
                    f"node {node_id!r} has more than one parent; use a fresh copy",
                    file=file,
                    path=path,
                )
            item = by_id[node_id]
            kind = item.get("type")
            if kind not in NODE_TYPES:
                raise DomainError(
                    f"node type {kind!r}; allowed: {', '.join(NODE_TYPES)}", file=file, path=path
                )
            index_of[node_id] = len(specs)
            atomic = None
            children = list(item.get("children") or [])
            if kind == LEAF:
                if children:
                    raise DomainError("a leaf has no children", file=file, path=path)
                atomic = _checked_atomic(item, vocabulary, file, path)
            elif kind == OR and len(children) < 2:
                raise DomainError(
                    f"an or-node needs at least 2 branches, has {len(children)}",
                    file=file,
                    path=path,
                )
            specs.append((node_id, kind, [], atomic, str(item.get("label", ""))))
            on_path.add(node_id)
            child_indices = []
            for child in children:
                if child not in by_id:
                    raise DomainError(f"unknown child id {child!r}", file=file, path=path)
                child_indices.append(visit(child, f"{path}/{child}"))
            on_path.discard(node_id)
            specs[index_of[node_id]][2].extend(child_indices)
            return index_of[node_id]

        visit(root, f"{where}/{root}")
        unreachable = sorted(set(by_id) - set(index_of))
        if unreachable:
            raise DomainError(
                f"nodes not reachable from the root: {', '.join(unreachable)}",
                file=file,
                path=where,
            )
        nodes = [
            Node(i, node_id, kind, tuple(children), atomic, label)
            for i, (node_id, kind, children, atomic, label) in enumerate(specs)
        ]
        return cls(nodes, task=task)


def _checked_atomic(item: dict, vocabulary: Vocabulary, file: str, path: str) -> AtomicAction:
    action, obj = item.get("action"), item.get("object")
    if (action, obj) == (TASK_FAIL, TASK_FAIL):
        return TASK_FAIL_ACTION
    if action not in vocabulary.actions:
        raise DomainError(
            f"unknown action {action!r}; allowed: {', '.join(vocabulary.actions)}, {TASK_FAIL}",
            file=file,
            path=path,
        )
    if obj not in vocabulary.objects:
        raise DomainError(
            f"unknown object {obj!r}; allowed: {', '.join(vocabulary.objects)}",
            file=file,
            path=path,
        )
    return AtomicAction(action, obj)


def _shared_prefix(parse_plan: Sequence[AtomicAction], steps: Sequence[AtomicAction]) -> int:
    """How many first steps `steps` shares with `parse_plan` (at most the parse's length)."""
    for i, (a, b) in enumerate(zip(parse_plan, steps, strict=False)):
        if a != b:
            return i
    return min(len(parse_plan), len(steps))


def plan_strings(plan: Iterable[AtomicAction]) -> list[str]:
    return [str(a) for a in plan]
