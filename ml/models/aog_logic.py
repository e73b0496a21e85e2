"""Soft logic over a task's AOG: how likely each node's subtree can be carried out.

An and-node needs all its children (product), an or-node any one (noisy-or): the graph's own
semantics, nothing about the domain. Our AOG-LSTM and our Action-LSTM both turn per-leaf
feasibility logits into per-node ones with `aggregate_feasibility`.
"""

from __future__ import annotations

import torch

from ml.encode.graphs import GraphTables
from ml.models.scripting import planning_version


def _log1mexp(x: torch.Tensor) -> torch.Tensor:
    """log(1 - exp(x)) for x <= 0, stable at both ends."""
    x = x.clamp(max=-1e-7)
    return torch.where(x > -0.6931, torch.log(-torch.expm1(x)), torch.log1p(-torch.exp(x)))


def aggregate_feasibility(
    tables: GraphTables,
    buffers: dict[str, torch.Tensor],
    rows: torch.Tensor,
    leaf_logit: torch.Tensor,
    floor: float = -30.0,
) -> torch.Tensor:
    """Soft logic over each sample's AOG: how likely each node's subtree can be carried out.

    A leaf holds with probability sigmoid(leaf_logit); an and-node needs all its children
    (product), an or-node any one (noisy-or). This is the AOG's own semantics, nothing about
    the domain. rows: (B,) task rows; leaf_logit: (B, max_leaves). Returns the log-odds per
    node, (B, n_nodes + 2) (the last two are the TRUE/FALSE scratch columns).
    """
    levels = [
        (buffers[f"level{h}_nodes"], buffers[f"level{h}_children"], buffers[f"level{h}_is_or"])
        for h in tables.levels_for(rows)
    ]  # per level, over every task row: (rows, M), (rows, M, C), (rows, M)
    # Planning calls this once per request on tiny tensors, where the cost is the ~200
    # operations' dispatch from Python; training, once per batch of many samples.
    if len(rows) == 1 and not torch.is_grad_enabled():
        # One task's indices are the same every call: taken from the graph tables once.
        row = int(rows[0])
        key = (row, buffers["leaf_node"].data_ptr(), buffers["leaf_mask"].data_ptr())
        cache = tables.__dict__.setdefault("_soft_logic_index", {})
        index = cache.get(key)
        if index is None:
            index = cache[key] = _index(rows, buffers["leaf_node"], buffers["leaf_mask"], levels)
        leaf_index, mask, indexed = index
        return planning_version(_soft_logic_indexed)(
            leaf_index, mask, indexed, leaf_logit, tables.n_nodes + 2, floor
        )
    args = (rows, buffers["leaf_node"], buffers["leaf_mask"], levels, leaf_logit)
    return planning_version(_soft_logic)(*args, tables.n_nodes + 2, floor)


def _soft_logic(
    rows: torch.Tensor,
    leaf_node: torch.Tensor,
    leaf_mask: torch.Tensor,
    levels: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    leaf_logit: torch.Tensor,
    n_cols: int,
    floor: float,
) -> torch.Tensor:
    """`aggregate_feasibility` over the task rows' leaves and levels, bottom-up."""
    leaf_index, mask, indexed = _index(rows, leaf_node, leaf_mask, levels)
    return _soft_logic_indexed(leaf_index, mask, indexed, leaf_logit, n_cols, floor)


def _index(
    rows: torch.Tensor,
    leaf_node: torch.Tensor,
    leaf_mask: torch.Tensor,
    levels: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
) -> tuple[torch.Tensor, torch.Tensor, list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]]:
    """What `_soft_logic_indexed` reads of the task rows' tables: the leaves' columns (twice,
    for p and 1 - p) and mask, and per level its nodes' columns, their children's columns
    (flat) and which of p, 1 - p each takes from the log1mexp side (an or-node's p, an
    and-node's 1 - p)."""
    batch = rows.shape[0]
    leaf_index = leaf_node[rows].expand(2, -1, -1)  # (2, B, L)
    indexed: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
    for level_nodes, level_children, level_is_or in levels:
        nodes, children, is_or = level_nodes[rows], level_children[rows], level_is_or[rows]
        flat = children.reshape(batch, -1).expand(2, -1, -1)  # (2, B, M * C)
        indexed.append((nodes.expand(2, -1, -1), flat, torch.stack([is_or, ~is_or])))
    return leaf_index, leaf_mask[rows], indexed


def _soft_logic_indexed(
    leaf_index: torch.Tensor,
    mask: torch.Tensor,
    levels: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]],
    leaf_logit: torch.Tensor,
    n_cols: int,
    floor: float,
) -> torch.Tensor:
    """The aggregation itself, from `_index`'s columns.

    log p and log(1 - p) of every column are kept side by side, (2, B, n_cols), so that each
    step is one operation for both: at a call's sizes an operation costs its dispatch."""
    batch = leaf_logit.shape[0]
    pq = leaf_logit.new_zeros(2, batch, n_cols)
    pq[1] = floor  # log(1 - p)
    pq[0, :, -1] = floor  # the FALSE column
    pq[1, :, -1] = 0.0
    # Padding leaves point at node 0, which the aggregation overwrites later: the root is
    # never a leaf of a real graph.
    leaves = torch.stack([leaf_logit, -leaf_logit])
    leaves = torch.nn.functional.logsigmoid(leaves).clamp(min=floor)  # (2, B, L)
    pq = pq.scatter(2, leaf_index, torch.where(mask, leaves, pq.gather(2, leaf_index)))
    for nodes, flat, from_log1mexp in levels:
        child = pq.gather(2, flat).view(2, batch, nodes.shape[2], -1)  # (2, B, M, C)
        # An and-node's log p is its children's sum, an or-node's log(1 - p) likewise; the
        # other of each pair is log(1 - exp(.)) of the first.
        sums = child.sum(-1).clamp(min=floor)  # (2, B, M): and-node log p, or-node log q
        other = _log1mexp(sums.flip(0)).clamp(min=floor)  # or-node log p, and-node log q
        pq = pq.scatter(2, nodes, torch.where(from_log1mexp, other, sums))
    return pq[0] - pq[1]
