"""Our AOG-LSTM's branch logits over every parse state of one task, as planning one scene
computes them: what depends on the task alone once per set of weights, the scene's part per
call.

Planning one scene scores every state of its task at once (ml.generate). Of the branch
inputs and the linear score (`branch_inputs`, `linear_branch_score`), about half the
operations read only the task's states and the weights: which branch slots an or-node has,
each branch's node, kind and objects, the weights its kind selects. Those are kept per task
row; `task_branch_logits` runs the rest, the same operations in the same order as the two
functions, so the logits are the same to the bit (tests/test_aog_scripted.py).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from ml.models.aog_scores import BRANCH_TABLES, branch_kinds


class TaskBranchTerms:
    """Per task row, the task-only terms of the branch logits over all its parse states;
    computed again when a weight (or a table) changes, as `LeafFeasibility.planned` does."""

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._rows: dict[int, list[torch.Tensor]] = {}
        self._held: tuple = ()

    def get(self, model: Any, row: int, states: torch.Tensor) -> list[torch.Tensor] | None:
        """The terms of task `row`, if `states` (1, S) is the row's own state list (as
        `ParseStates.task_index` holds it); else None (the general path scores it)."""
        ids, _ = model.states.task_index(row)
        if states.shape != (1, ids.shape[0]) or states.data_ptr() != ids.data_ptr():
            return None
        scorer = model.scorer
        table = model.states.tensors()
        weights = (scorer.feasible.weight, scorer.distance.weight, scorer.weights.weight)
        weights += (scorer.bias.weight, scorer.where)
        # The parse-state tables are rebuilt (a new dict of new tensors) when states are
        # added, never written in place (and, made while planning, they keep no version
        # counter): known by identity, held in the key so that no other object takes it.
        key = (*((w.data_ptr(), w._version) for w in weights), id(ids), id(table))
        if key != self._key:
            self._key, self._rows, self._held = key, {}, (ids, table)
        terms = self._rows.get(row)
        if terms is None:
            with torch.no_grad():
                terms = self._rows[row] = task_terms(
                    states,
                    *(table[name] for name in BRANCH_TABLES),
                    scorer.feasible.weight,
                    scorer.distance.weight,
                    scorer.weights.weight,
                    scorer.bias.weight,
                    scorer.where,
                    model.max_branches,
                    scorer.n_a,
                    model.codec.scenes.n_objects + 1,
                    model.state_dim,
                )
        return terms


def task_terms(
    states: torch.Tensor,
    branch_node: torch.Tensor,
    first_object_of: torch.Tensor,
    last_object_of: torch.Tensor,
    last_leaf_object_of: torch.Tensor,
    branch_kind: torch.Tensor,
    first_action: torch.Tensor,
    n_branches: torch.Tensor,
    feasible_weight: torch.Tensor,
    distance_weight: torch.Tensor,
    state_weight: torch.Tensor,
    bias_weight: torch.Tensor,
    where: torch.Tensor,
    n_b: int,
    n_a: int,
    n_cols: int,
    s: int,
) -> list[torch.Tensor]:
    """`branch_inputs`' and `linear_branch_score`'s task-only terms for states (B, T), in
    the order `task_branch_logits` reads them."""
    batch, steps = states.shape
    invalid = ~(torch.arange(n_b) < n_branches[states].unsqueeze(-1))  # (B, T, n_b)
    nodes = branch_node[states].view(batch, -1)  # (B, T * n_b)
    first_object = first_object_of[states]  # (B, T, n_b)
    last_object = last_object_of[states]  # (B, T, n_a)
    # branch_distances' indices, over the scenes repeated for their T steps.
    flat_first = first_object.flatten(0, 1)  # (B * T, n_b)
    agent = torch.full((batch * steps, 1), n_cols - 1, dtype=last_object.dtype)
    targets = torch.cat([last_object.flatten(0, 1), agent], dim=1)  # (B * T, n_a + 1)
    distance_rows = flat_first.unsqueeze(-1).expand(batch * steps, n_b, n_cols)
    distance_columns = targets.unsqueeze(1).expand(batch * steps, n_b, targets.shape[1])
    seen_index = first_object.flatten(1).clamp(max=n_cols - 2)  # the present flags' columns
    first_index = first_object.view(batch, -1, 1).expand(-1, -1, s)
    previous = last_leaf_object_of[states]  # (B, T)
    previous_index = previous.unsqueeze(-1).expand(-1, -1, s)
    kind = branch_kinds(branch_kind[states], first_action[states], n_a)
    inputs = kind != n_a
    state_mask = (kind < n_a).unsqueeze(-1)
    not_among = ~(kind == n_a + 1)
    subtree = kind > n_a
    feasible_w = F.softplus(torch.embedding(feasible_weight, kind))
    distance_w = torch.embedding(distance_weight, kind).squeeze(-1)
    state_w = torch.embedding(state_weight, kind)
    bias = torch.embedding(bias_weight, kind).squeeze(-1)
    mix = where.softmax(0)
    return [
        invalid,
        nodes,
        distance_rows,
        distance_columns,
        seen_index,
        first_index,
        previous_index,
        inputs,
        state_mask,
        not_among,
        subtree,
        feasible_w,
        distance_w,
        state_w,
        bias,
        mix,
    ]


def task_branch_logits(
    feasibility: torch.Tensor,
    object_state: torch.Tensor,
    distances: torch.Tensor,
    present: torch.Tensor,
    terms: list[torch.Tensor],
    n_b: int,
    absent_distance: float,
    distance_scale: float,
    neg_inf: float,
) -> torch.Tensor:
    """Branch logits (B, T, n_b) from the scene's tensors and `task_terms`: `branch_inputs`
    then `linear_branch_score` then the mask, their scene-dependent operations in order."""
    invalid, nodes, distance_rows, distance_columns = terms[0], terms[1], terms[2], terms[3]
    seen_index, first_index, previous_index = terms[4], terms[5], terms[6]
    inputs, state_mask, not_among, subtree = terms[7], terms[8], terms[9], terms[10]
    feasible_w, distance_w, state_w = terms[11], terms[12], terms[13]
    bias, mix = terms[14], terms[15]
    batch, steps = invalid.shape[0], invalid.shape[1]
    s = object_state.shape[-1]
    feasible = feasibility.gather(1, nodes).view(batch, steps, n_b, 1)
    feasible = torch.cat([feasible.clamp(-15, 15), F.logsigmoid(feasible).clamp(min=-15)], -1)
    feasible = feasible / 5
    repeated = distances.unsqueeze(1).expand(-1, steps, -1, -1).flatten(0, 1)
    dist = repeated.gather(1, distance_rows).gather(2, distance_columns).view(batch, steps, n_b, -1)
    seen = present.gather(1, seen_index)
    dist = torch.where(seen.view(batch, steps, n_b, 1), dist, absent_distance)
    dist = dist * distance_scale
    first_state = object_state.gather(1, first_index).view(batch, steps, n_b, s)
    prev_state = object_state.gather(1, previous_index)  # (B, T, s)
    in_scene = first_state[..., :1] > 0
    x = torch.where(in_scene, first_state, prev_state.unsqueeze(2))  # (B, T, n_b, s)
    # linear_branch_score
    now = (dist * mix).sum(-1) * inputs
    x = x * state_mask
    feasible = torch.stack([feasible[..., 0] * not_among, feasible[..., 1]], dim=-1)
    score = (feasible_w * feasible).sum(-1) * subtree
    score = score + distance_w * now
    score = score + (state_w * x).sum(-1)
    score = score + bias
    return score.masked_fill(invalid, neg_inf)
