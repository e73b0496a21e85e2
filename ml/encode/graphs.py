"""The static structure of every task's AOG as tensors, one row per task.

`GraphTables(domain)` holds, per task, its leaves (action, object, the leaves that surely
precede each one in any plan), and the node levels for bottom-up aggregation over the graph.
Generic: it reads the AOG structure only.
"""

from __future__ import annotations

import numpy as np
import torch

from ml.domain.aog import AND, AOG, LEAF, OR
from ml.domain.domain import Domain
from ml.encode.plans import AtomicIndex


class GraphTables:
    """Per task (a row, in the domain's task order): leaves, node levels, leaf context.

    Leaves are numbered per task in pre-order (position `l`); `leaf_node[row, l]` is the node.
    `levels` lists, deepest first, the non-leaf nodes of each height with their children
    (padded with the `TRUE`/`FALSE` scratch columns `n_nodes`/`n_nodes + 1`), so that a
    bottom-up aggregation over every task's graph is a handful of gathers.
    """

    def __init__(self, domain: Domain) -> None:
        vocab = domain.vocabulary
        self.domain = domain
        self.task_names = domain.task_names
        self.task_row = {name: r for r, name in enumerate(self.task_names)}
        self.action_index = {a: i for i, a in enumerate(vocab.action_tokens)}
        self.object_index = {o: i for i, o in enumerate(vocab.object_tokens)}
        self.n_actions = len(vocab.action_tokens)
        self.n_objects = len(vocab.object_tokens)
        aogs = [domain.task(n).aog for n in self.task_names]
        self.n_rows = len(aogs)
        self.n_nodes = max(len(a) for a in aogs)
        self.max_leaves = max(max(len(a.leaves()) for a in aogs), 1)
        self.max_branches = max(
            (a.n_branches(o) for a in aogs for o in a.or_node_indices), default=2
        )
        self.task_number = torch.tensor([domain.task(n).index for n in self.task_names])

        shape = (self.n_rows, self.max_leaves)
        self.leaf_action = np.full(shape, self.n_actions, dtype=np.int64)  # pad = n_actions
        self.leaf_object = np.full(shape, self.n_objects, dtype=np.int64)
        self.leaf_node = np.zeros(shape, dtype=np.int64)
        self.leaf_mask = np.zeros(shape, dtype=bool)
        # What the plan surely does before a leaf (see _plan_predecessors), as atomic actions
        # (their atomic ids) and as the objects they involve.
        index = AtomicIndex.of(domain.vocabulary)
        self.leaf_preceding = np.zeros((self.n_rows, self.max_leaves, index.stop), np.float32)
        self.leaf_context = np.zeros((self.n_rows, self.max_leaves, self.n_objects), np.float32)
        self.leaf_position: list[dict[int, int]] = []  # per row: node -> leaf position
        for r, aog in enumerate(aogs):
            positions: dict[int, int] = {}
            for node in aog.nodes:
                if node.type != LEAF:
                    continue
                l = len(positions)  # noqa: E741
                positions[node.index] = l
                a = self.action_index[node.atomic.action]
                o = self.object_index[node.atomic.object]
                self.leaf_action[r, l], self.leaf_object[r, l] = a, o
                self.leaf_node[r, l] = node.index
                self.leaf_mask[r, l] = True
            for node_index, l in positions.items():  # noqa: E741
                for step in _plan_predecessors(aog, node_index):
                    self.leaf_preceding[r, l, index.id_of(step)] = 1.0
                    self.leaf_context[r, l, self.object_index[step.object]] = 1.0
            self.leaf_position.append(positions)

        # Heights: a leaf is 0, an inner node 1 + its tallest child (an empty and-node is 1).
        heights = []
        for aog in aogs:
            h = [0] * len(aog)
            for node in reversed(aog.nodes):
                if node.type != LEAF:
                    h[node.index] = 1 + max((h[c] for c in node.children), default=0)
            heights.append(h)
        self.levels: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        true_col, false_col = self.n_nodes, self.n_nodes + 1
        max_height = max(max(h) for h in heights)
        for height in range(1, max_height + 1):
            per_row = [
                [n for n in aog.nodes if heights[r][n.index] == height]
                for r, aog in enumerate(aogs)
            ]
            width = max(len(p) for p in per_row)
            n_children = max((len(n.children) for p in per_row for n in p), default=1) or 1
            nodes = np.full((self.n_rows, width), true_col, dtype=np.int64)
            # Padding nodes write into the TRUE column and must leave it true: and-nodes
            # over TRUE children stay true.
            children = np.full((self.n_rows, width, n_children), true_col, dtype=np.int64)
            is_or = np.zeros((self.n_rows, width), dtype=bool)
            for r, p in enumerate(per_row):
                for j, node in enumerate(p):
                    nodes[r, j] = node.index
                    is_or[r, j] = node.type == OR
                    pad = false_col if node.type == OR else true_col
                    kids = list(node.children) + [pad] * (n_children - len(node.children))
                    children[r, j] = kids
                    assert node.type in (AND, OR)
            self.levels.append((nodes, children, is_or))
        # Per row, the levels its aggregation must run: those holding one of its nodes, and, if
        # it has padding anywhere, one level with padding (padding writes the TRUE column, with
        # the same value however often), so that leaving out the others changes no bit.
        self.row_levels: list[tuple[int, ...]] = []
        for r in range(self.n_rows):
            level_nodes = [nodes[r] for nodes, _, _ in self.levels]
            real = [h for h, nodes in enumerate(level_nodes) if (nodes < true_col).any()]
            padded = [h for h, nodes in enumerate(level_nodes) if (nodes == true_col).any()]
            if padded and not set(padded) & set(real):
                real.append(padded[0])
            self.row_levels.append(tuple(sorted(real)))

    def levels_for(self, rows: torch.Tensor) -> tuple[int, ...]:
        """The levels an aggregation over these task rows runs: the union of `row_levels`
        (a shallow task need not pay for the deepest graph's levels)."""
        distinct = set(rows.tolist())
        if len(distinct) == 1:
            return self.row_levels[distinct.pop()]
        return tuple(sorted(set().union(*(self.row_levels[r] for r in distinct))))

    def tensors(self) -> dict[str, torch.Tensor]:
        """The static tables as tensors (what the models register as buffers)."""
        out = {
            "leaf_action": torch.from_numpy(self.leaf_action),
            "leaf_object": torch.from_numpy(self.leaf_object),
            "leaf_node": torch.from_numpy(self.leaf_node),
            "leaf_mask": torch.from_numpy(self.leaf_mask),
            "leaf_preceding": torch.from_numpy(self.leaf_preceding),
            "leaf_context": torch.from_numpy(self.leaf_context),
            "task_number": self.task_number,
        }
        for h, (nodes, children, is_or) in enumerate(self.levels):
            out[f"level{h}_nodes"] = torch.from_numpy(nodes)
            out[f"level{h}_children"] = torch.from_numpy(children)
            out[f"level{h}_is_or"] = torch.from_numpy(is_or)
        return out


def _plan_predecessors(aog: AOG, index: int) -> list:
    """The atomic actions that surely come before node `index` in any plan reaching it: the
    leaves under the earlier children of each and-node on the path from the root, except
    those under a choice between alternatives (an or-node with two non-empty branches: which
    one is taken is not known here). Optional steps (an or-node of one step or nothing)
    count: whether or not the step is taken, the plan involves its object."""
    parent = {c: n.index for n in aog.nodes for c in n.children}
    out = []
    child = index
    while child in parent:
        up = aog.nodes[parent[child]]
        if up.type == AND:
            for sibling in up.children[: up.children.index(child)]:
                out.extend(_certain_leaves(aog, sibling))
        child = up.index
    return out


def _certain_leaves(aog: AOG, index: int) -> list:
    node = aog.nodes[index]
    if node.type == LEAF:
        return [node.atomic]
    if node.type == OR:
        non_empty = [c for c in node.children if aog.leaves_under(c)]
        if len(non_empty) > 1:
            return []
        return [a for c in non_empty for a in _certain_leaves(aog, c)]
    return [a for c in node.children for a in _certain_leaves(aog, c)]
