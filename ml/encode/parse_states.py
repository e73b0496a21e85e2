"""The parse states of a domain's AOGs: (task, choice prefix), numbered, as tensors.

A state knows the or-node to decide next, its branches (subtree node, leaves, first leaf),
the paper's AOG encoding of the graph pruned so far, and where the plan so far has been (per
primitive action, the object of the most recent leaf with that action). Transitions
`(state, branch) -> state` are cached, so generation steps every sample together with
tensor gathers only. Generic: it reads the AOG structure and the plan prefix only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from ml.domain.aog import AOG, LEAF
from ml.encode.aog import AOGEncoder
from ml.encode.graphs import GraphTables

COMPLETE = -1  # the transition target when a choice completes the parse
INVALID = -2  # a branch the or-node does not have


class ParseStates:
    """The (task, choice prefix) states met so far, numbered, with their features as tensors.

    Numbering is lazy: `state(task_row, prefix)` adds a state on first sight, and
    `advance(states, choices)` follows `(state, branch)` transitions, adding the few distinct
    targets a step reaches. Tensors are rebuilt only when states were added.
    """

    def __init__(self, tables: GraphTables, aog_encoder: AOGEncoder | None = None) -> None:
        self.tables = tables
        self.domain = tables.domain
        self.encoder = aog_encoder or AOGEncoder(self.domain.max_nodes, self.domain.vocabulary)
        self._aogs = [self.domain.task(n).aog for n in tables.task_names]
        self._ids: dict[tuple[int, tuple[int, ...]], int] = {}
        self._keys: list[tuple[int, tuple[int, ...]]] = []
        self._rows: list[dict[str, np.ndarray | int]] = []
        self._next: dict[tuple[int, int], int] = {}
        self._tensors: dict[str, torch.Tensor] | None = None
        self._transitions: torch.Tensor | None = None
        self._by_task: dict[int, list[int]] | None = None
        self._task_index: dict[int, tuple[torch.Tensor, dict[int, int]]] = {}
        self._transition_rows: tuple[torch.Tensor, list[list[int]]] | None = None

    def __len__(self) -> int:
        return len(self._keys)

    def key(self, state: int) -> tuple[int, tuple[int, ...]]:
        return self._keys[state]

    def state(self, task_row: int, prefix: Sequence[int]) -> int:
        """The id of (task, prefix); the prefix must leave an or-node to decide."""
        key = (int(task_row), tuple(int(c) for c in prefix))
        found = self._ids.get(key)
        if found is not None:
            return found
        aog = self._aogs[key[0]]
        walk = aog.walk(key[1])
        if walk.complete:
            raise ValueError(f"the choices {list(key[1])} complete the parse of {aog.task!r}")
        self._rows.append(self._describe(key[0], aog, key[1], walk))
        self._ids[key] = len(self._keys)
        self._keys.append(key)
        self._tensors = None
        self._by_task = None
        return self._ids[key]

    def _describe(self, row: int, aog: AOG, prefix: tuple[int, ...], walk) -> dict:
        t = self.tables
        or_node = walk.next_or_node
        children = aog.nodes[or_node].children
        n_b = t.max_branches
        branch_node = np.full(n_b, t.n_nodes + 1, dtype=np.int64)  # pad: the FALSE column
        branch_leaves = np.zeros((n_b, t.max_leaves), dtype=np.float32)
        first_leaf = np.full(n_b, t.max_leaves, dtype=np.int64)  # pad: no leaf
        first_object = np.full(n_b, t.n_objects, dtype=np.int64)  # pad: the agent column
        first_action = np.full(n_b, t.n_actions, dtype=np.int64)  # pad: "no action"
        # What kind of branch: 0 = a single leaf, 1 = empty (ε), 2 = a subtree whose
        # alternatives are all subtrees, 3 = a subtree beside a leaf or an empty branch (e.g.
        # "the plan, or fail"), 4 = padding.
        branch_kind = np.full(n_b, 4, dtype=np.int64)
        positions = t.leaf_position[row]
        for b, child in enumerate(children):
            branch_node[b] = child
            leaves = [positions[i] for i in range(child, aog.subtree_end[child]) if i in positions]
            branch_leaves[b, leaves] = 1.0
            if leaves:
                first_leaf[b] = leaves[0]
                first_object[b] = t.leaf_object[row, leaves[0]]
                first_action[b] = t.leaf_action[row, leaves[0]]
            node_type = aog.nodes[child].type
            branch_kind[b] = 0 if node_type == LEAF else (1 if not leaves else 2)
        subtrees = branch_kind[: len(children)] == 2
        if subtrees.any() and not subtrees.all():
            branch_kind[: len(children)][subtrees] = 3
        # Where the plan so far has been: per primitive action, the object of its most recent
        # leaf; the agent's initial position (column n_objects) where it has not occurred.
        last_object = np.full(t.n_actions, t.n_objects, dtype=np.int64)
        has_action = np.zeros(t.n_actions, dtype=np.float32)
        last_action, last_obj = t.n_actions, t.n_objects  # "nothing yet" tokens
        for step in walk.plan:
            a, o = t.action_index[step.action], t.object_index[step.object]
            last_object[a], has_action[a] = o, 1.0
            last_action, last_obj = a, o
        return {
            "task_row": row,
            "or_node": or_node,
            "n_branches": len(children),
            "depth": len(prefix),
            "plan_length": len(walk.plan),
            "branch_node": branch_node,
            "branch_leaves": branch_leaves,
            "first_leaf": first_leaf,
            "first_object": first_object,
            "first_action": first_action,
            "branch_kind": branch_kind,
            "last_object": last_object,
            "has_action": has_action,
            "last_action": last_action,
            "last_leaf_object": last_obj,
            "aog": self.encoder.encode(aog, aog.kept_mask(prefix)),
        }

    def sequence(self, task_row: int, choices: Sequence[int]) -> list[int]:
        """The states a complete choice list passes through, one per or-node decision."""
        return [self.state(task_row, choices[:k]) for k in range(len(choices))]

    def of_task(self, task_row: int) -> list[int]:
        """The ids of the task's states numbered so far, its root first."""
        if self._by_task is None:
            by_task: dict[int, list[int]] = {}
            for state, (row, _) in enumerate(self._keys):
                by_task.setdefault(row, []).append(state)
            self._by_task = by_task
        return self._by_task.get(int(task_row), [])

    def task_index(self, task_row: int) -> tuple[torch.Tensor, dict[int, int]]:
        """`of_task` as a tensor, and each state's position in it; built once per task (a
        planner asks for them with every request)."""
        found = self._task_index.get(task_row)
        if found is None:
            ids = self.of_task(task_row)
            with torch.inference_mode(False):  # kept for calls with gradients on too
                found = (torch.tensor(ids), {state: i for i, state in enumerate(ids)})
            self._task_index[task_row] = found
        return found

    def tensors(self) -> dict[str, torch.Tensor]:
        if self._tensors is None:
            keys = self._rows[0].keys() if self._rows else ()
            rows = self._rows
            self._tensors = {k: torch.from_numpy(np.stack([r[k] for r in rows])) for k in keys}
        return self._tensors

    def expand_all(self, max_states: int = 200_000) -> None:
        """Number every reachable state of every task (breadth-first), so that decoding never
        meets a new one. A domain past `max_states` is refused with a message."""
        frontier = [self.state(row, ()) for row in range(self.tables.n_rows)]
        while frontier:
            nxt = []
            for s in frontier:
                row, prefix = self._keys[s]
                for b in range(int(self._rows[s]["n_branches"])):
                    if (s, b) in self._next:
                        continue
                    new_prefix = (*prefix, b)
                    if self._aogs[row].walk(new_prefix).complete:
                        self._next[(s, b)] = COMPLETE
                        continue
                    known = len(self._keys)
                    target = self.state(row, new_prefix)
                    self._next[(s, b)] = target
                    if target >= known:
                        nxt.append(target)
                if len(self._keys) > max_states:
                    raise ValueError(
                        f"the domain's AOGs have more than {max_states} parse states; "
                        "split the larger graphs into tasks"
                    )
            frontier = nxt
        self._transitions = None

    def transitions(self) -> torch.Tensor:
        """(n_states, max_branches): the next state, COMPLETE, or INVALID (no such branch).

        Call after `expand_all`; a transition not yet numbered reads as INVALID."""
        if self._transitions is None or self._transitions.shape[0] != len(self):
            table = torch.full((len(self), self.tables.max_branches), INVALID, dtype=torch.long)
            for (s, b), target in self._next.items():
                table[s, b] = target
            self._transitions = table
        return self._transitions

    def transition_rows(self) -> list[list[int]]:
        """`transitions()` as Python lists, for walks that read one entry at a time; converted
        once per table, not once per walk."""
        table = self.transitions()
        if self._transition_rows is None or self._transition_rows[0] is not table:
            self._transition_rows = (table, table.tolist())
        return self._transition_rows[1]

    def advance(self, states: torch.Tensor, choices: torch.Tensor) -> torch.Tensor:
        """Next states for (B,) states and their chosen branches; COMPLETE where done."""
        pairs = states * self.tables.max_branches + choices
        out = torch.empty_like(states)
        unique, inverse = torch.unique(pairs, return_inverse=True)
        targets = []
        for p in unique.tolist():
            s, b = divmod(p, self.tables.max_branches)
            nxt = self._next.get((s, b))
            if nxt is None:
                row, prefix = self._keys[s]
                new_prefix = (*prefix, b)
                if self._aogs[row].walk(new_prefix).complete:
                    nxt = COMPLETE
                else:
                    nxt = self.state(row, new_prefix)
                self._next[(s, b)] = nxt
                self._transitions = None
            targets.append(nxt)
        out = torch.tensor(targets, dtype=states.dtype)[inverse]
        return out
