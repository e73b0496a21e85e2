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
    args = (rows, buffers["leaf_node"], buffers["leaf_mask"], levels, leaf_logit)
    # Planning calls this once per request on tiny tensors, where the cost is the ~200
    # operations' dispatch from Python; training, once per batch of many samples.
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
    batch = leaf_logit.shape[0]
    leaf_nodes, mask = leaf_node[rows], leaf_mask[rows]  # (B, L)
    log_p = leaf_logit.new_zeros(batch, n_cols)
    log_q = leaf_logit.new_full((batch, n_cols), floor)  # log(1 - p)
    log_p[:, -1] = floor  # the FALSE column
    log_q[:, -1] = 0.0
    # Padding leaves point at node 0, which the aggregation overwrites later: the root is
    # never a leaf of a real graph.
    lp = torch.nn.functional.logsigmoid(leaf_logit).clamp(min=floor)
    lq = torch.nn.functional.logsigmoid(-leaf_logit).clamp(min=floor)
    log_p = log_p.scatter(1, leaf_nodes, torch.where(mask, lp, log_p.gather(1, leaf_nodes)))
    log_q = log_q.scatter(1, leaf_nodes, torch.where(mask, lq, log_q.gather(1, leaf_nodes)))
    for level_nodes, level_children, level_is_or in levels:
        nodes, children, is_or = level_nodes[rows], level_children[rows], level_is_or[rows]
        flat = children.reshape(batch, -1)
        child_p = log_p.gather(1, flat).view_as(children)
        child_q = log_q.gather(1, flat).view_as(children)
        and_p = child_p.sum(-1).clamp(min=floor)
        or_q = child_q.sum(-1).clamp(min=floor)
        new_p = torch.where(is_or, _log1mexp(or_q).clamp(min=floor), and_p)
        new_q = torch.where(is_or, or_q, _log1mexp(and_p).clamp(min=floor))
        log_p = log_p.scatter(1, nodes, new_p)
        log_q = log_q.scatter(1, nodes, new_q)
    return log_p - log_q
