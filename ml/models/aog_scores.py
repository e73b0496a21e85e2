"""The two scoring parts of our AOG-LSTM (ml.models.aog_lstm_ours):
per-leaf feasibility in the scene, and per-branch scores at an or-node.

Both are linear models over generic inputs (object states, distances, the AOG's structure),
with weights shared across actions and objects so that what the annotations teach about
one pair or task carries over to the others, unseen tasks included.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.graphs import GraphTables
from ml.models.scripting import planning_version

if TYPE_CHECKING:
    from ml.models.config import AOGLSTMConfig

# The starting logit of "a leaf acting on an object the scene lacks can be done": sigmoid(-10)
# ~ 5e-5, i.e. "it cannot", in any domain (a plan step needs its object). A prior, learnt from
# there; never read from the environment, so a checkpoint means the same everywhere.
ABSENT_PRIOR = -10.0


class LeafFeasibility(nn.Module):
    """The log-odds that each leaf of the task's graph can be carried out in the scene.

    A logistic model per atomic action over its object's state (present + attribute one-hots)
    and the atomic actions that precede the leaf in the graph (a step may be made possible by
    an earlier one). The weights are the sum of a per-(action, object), a per-action and a
    per-object part, so that what is learnt about `grasp` or about `pot` carries over to
    pairs and tasks seen rarely or never.
    """

    def __init__(self, tables: GraphTables, state_dim: int, is_class: torch.Tensor) -> None:
        super().__init__()
        self.n_a, self.n_o = tables.n_actions, tables.n_objects
        n_pairs = self.n_a * self.n_o
        self.pair = nn.Embedding(n_pairs, state_dim)
        self.action = nn.Embedding(self.n_a, state_dim)
        self.preceding = nn.Embedding(n_pairs, n_pairs)
        # The state of each object that the plan involves before the leaf, per atomic action
        # (pouring into the cup may depend on the source poured from) ...
        self.context = nn.Embedding(n_pairs * self.n_o, state_dim)
        # ... and per object, whatever the leaf ("a source poured from must hold water"):
        # applied to the leaf's own object too, so what one leaf teaches about an object
        # holds for every leaf that involves it.
        self.involved = nn.Embedding(self.n_o, state_dim)
        self.bias = nn.Embedding(n_pairs, 1)
        # What acting on (or with) an object the scene lacks does to a leaf: learnt, but
        # starting from "it blocks the step", the prior every grounded plan shares; the
        # annotations alone have too few infeasible scenes to find it for every object.
        self.absent = nn.Parameter(torch.tensor(ABSENT_PRIOR))
        self.register_buffer("is_class", is_class, persistent=False)
        for emb in (self.pair, self.action, self.preceding, self.context, self.involved):
            nn.init.normal_(emb.weight, std=0.01)
        # Start optimistic: a plan of ~15 leaves is then feasible with probability ~0.8.
        nn.init.constant_(self.bias.weight, 4.0)

    def forward(
        self,
        object_state: torch.Tensor,
        leaf_action: torch.Tensor,
        leaf_object: torch.Tensor,
        preceding: torch.Tensor,
        context: torch.Tensor,
    ) -> torch.Tensor:
        return planning_version(leaf_logit)(
            object_state,
            leaf_action,
            leaf_object,
            preceding,
            context,
            self.pair.weight,
            self.action.weight,
            self.preceding.weight,
            self.context.weight,
            self.involved.weight,
            self.bias.weight,
            self.absent,
            self.is_class,
            self.n_a,
            self.n_o,
        )

    def planned(
        self,
        object_state: torch.Tensor,
        rows: list[int],
        leaf_action: torch.Tensor,
        leaf_object: torch.Tensor,
        preceding: torch.Tensor,
        context: torch.Tensor,
    ) -> torch.Tensor:
        """`forward` for the task rows `rows` while planning (no gradients): the leaves'
        task-only terms (`leaf_task_terms`, half the operations) come from a cache of every
        row's, kept until a weight changes. The tables are the model's, for every row."""
        by_row, every_row, pairs = self._task_terms(leaf_action, leaf_object, preceding, context)
        if len(rows) == 1:
            terms = by_row[rows[0]]
        elif pairs is not None:
            # A batch reads only the (leaf, object) pairs its leaves involve (a fifth of them
            # in the household domain) instead of every row's whole relation table.
            index = torch.tensor(rows)
            # (The relation and context terms are the pairs' business: not indexed.)
            terms = tuple(t[:0] if k in PAIRS_READ else t[index] for k, t in enumerate(every_row))
            return planning_version(leaf_logit_by_pairs)(
                object_state,
                terms,
                tuple(t[index] for t in pairs),
                self.involved.weight,
                self.absent,
                self.is_class,
                self.n_o,
            )
        else:
            index = torch.tensor(rows)
            terms = tuple(t[index] for t in every_row)
        return planning_version(leaf_logit_in_scene)(
            object_state, terms, self.involved.weight, self.absent, self.is_class, self.n_o
        )

    def _task_terms(
        self,
        leaf_action: torch.Tensor,
        leaf_object: torch.Tensor,
        preceding: torch.Tensor,
        context: torch.Tensor,
    ) -> tuple[list[LeafTerms], LeafTerms, ContextPairs | None]:
        """Every row's task terms, each row's alone (views), and every row's involved pairs
        (`context_pairs`), computed once per set of weights: an optimiser step or a loaded
        state dict writes the weights in place, which bumps their version, and the next call
        computes the terms again."""
        weights = (self.pair.weight, self.action.weight, self.preceding.weight)
        weights += (self.context.weight, self.bias.weight)
        tables = (leaf_action, leaf_object, preceding, context)  # the model's, never written
        key = (*((w.data_ptr(), w._version) for w in weights), *map(id, tables))
        cached = self.__dict__.get("_task_terms_cache")
        if cached is None or cached[0] != key:
            with torch.no_grad():
                every_row = leaf_task_terms(
                    leaf_action,
                    leaf_object,
                    preceding,
                    context,
                    self.pair.weight,
                    self.action.weight,
                    self.preceding.weight,
                    self.context.weight,
                    self.bias.weight,
                    self.n_a,
                    self.n_o,
                )
            by_row = [tuple(t[r : r + 1] for t in every_row) for r in range(len(leaf_action))]
            pairs = context_pairs(every_row[RELATION], context)
            # The tables are held with the key, so that their ids stay theirs.
            cached = (key, by_row, every_row, pairs, tables)
            self.__dict__["_task_terms_cache"] = cached
        return cached[1], cached[2], cached[3]

    def l1(self) -> torch.Tensor:
        # Only the specific weights (per pair) pay: shared ones (per action, per object
        # involved) are few and hold across pairs, the explanation to prefer. (Measured on
        # a dev set: penalising the shared ones too costs ~1 point of sequence accuracy.)
        return sum(e.weight.abs().sum() for e in (self.pair, self.preceding, self.context))


def leaf_logit(
    object_state: torch.Tensor,
    leaf_action: torch.Tensor,
    leaf_object: torch.Tensor,
    preceding: torch.Tensor,
    context: torch.Tensor,
    pair_weight: torch.Tensor,
    action_weight: torch.Tensor,
    preceding_weight: torch.Tensor,
    context_weight: torch.Tensor,
    involved_weight: torch.Tensor,
    bias_weight: torch.Tensor,
    absent_weight: torch.Tensor,
    is_class: torch.Tensor,
    n_a: int,
    n_o: int,
) -> torch.Tensor:
    """`LeafFeasibility`'s log-odds (B, L), a function of its weights (so that planning can
    run it as TorchScript): the leaves' task-only terms, then the scene's.

    object_state: (B, n + 1, s) with a zero row for "no object"; leaves: (B, L);
    preceding: (B, L, n_a * n_o); context: (B, L, n_o) objects involved before the leaf."""
    terms = leaf_task_terms(
        leaf_action,
        leaf_object,
        preceding,
        context,
        pair_weight,
        action_weight,
        preceding_weight,
        context_weight,
        bias_weight,
        n_a,
        n_o,
    )
    return leaf_logit_in_scene(object_state, terms, involved_weight, absent_weight, is_class, n_o)


# (leaf_object, context, weights, bias, prior, relation, involved): `leaf_task_terms`.
LeafTerms = tuple[
    torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor
]
CONTEXT, RELATION = 1, 5
# The terms `leaf_logit_by_pairs` reads from its pairs instead (not indexed for a batch).
PAIRS_READ = (CONTEXT, RELATION)


def leaf_task_terms(
    leaf_action: torch.Tensor,
    leaf_object: torch.Tensor,
    preceding: torch.Tensor,
    context: torch.Tensor,
    pair_weight: torch.Tensor,
    action_weight: torch.Tensor,
    preceding_weight: torch.Tensor,
    context_weight: torch.Tensor,
    bias_weight: torch.Tensor,
    n_a: int,
    n_o: int,
) -> LeafTerms:
    """What `leaf_logit` reads of the leaves and the weights alone, whatever the scene: the
    leaf's object and context, and per leaf its state weights (B, L, s), bias and preceding
    term (B, L), context weights (B, L, n_o, s) and the objects it involves (B, L, n_o)."""
    s = pair_weight.shape[-1]
    a = leaf_action.clamp(max=n_a - 1)  # padding leaves are masked downstream
    o = leaf_object.clamp(max=n_o - 1)
    pair = a * n_o + o
    weights = torch.embedding(pair_weight, pair) + torch.embedding(action_weight, a)  # (B, L, s)
    bias = torch.embedding(bias_weight, pair).squeeze(-1)  # (B, L)
    prior = (torch.embedding(preceding_weight, pair) * preceding).sum(-1)  # (B, L)
    relation = context_weight.view(-1, n_o, s)[pair]  # (B, L, n_o, s)
    involved = (context + F.one_hot(o, n_o)).clamp(max=1)  # (B, L, n_o)
    return leaf_object, context, weights, bias, prior, relation, involved


def leaf_logit_in_scene(
    object_state: torch.Tensor,
    terms: LeafTerms,
    involved_weight: torch.Tensor,
    absent_weight: torch.Tensor,
    is_class: torch.Tensor,
    n_o: int,
) -> torch.Tensor:
    """`leaf_logit` from the leaves' `leaf_task_terms` and the scene's object states."""
    relation, context = terms[5], terms[1]  # RELATION, CONTEXT (TorchScript: literals)
    states = object_state[:, None, :n_o]  # (B, 1, n_o, s)
    scores = (relation * states).sum(-1) * context  # (B, L, n_o)
    return _leaf_logit(object_state, terms, scores, involved_weight, absent_weight, is_class, n_o)


def _leaf_logit(
    object_state: torch.Tensor,
    terms: LeafTerms,
    context_scores: torch.Tensor,
    involved_weight: torch.Tensor,
    absent_weight: torch.Tensor,
    is_class: torch.Tensor,
    n_o: int,
) -> torch.Tensor:
    """`leaf_logit_in_scene` given its context term per leaf and object (B, L, n_o)."""
    leaf_object, _, weights, bias, prior, _, involved = terms
    s = object_state.shape[-1]
    own = object_state.gather(1, leaf_object.unsqueeze(-1).expand(-1, -1, s))  # (B, L, s)
    logit = (weights * own).sum(-1) + bias  # (B, L)
    logit = logit + prior
    logit = logit + context_scores.sum(-1)
    need = (involved_weight * object_state[:, :n_o]).sum(-1)  # (B, n_o)
    logit = logit + (involved * need.unsqueeze(1)).sum(-1)
    # Scene objects the leaf involves that the scene lacks (never `water`: no class).
    absent = (1 - object_state[:, :n_o, 0]) * is_class  # (B, n_o)
    return logit + absent_weight * (involved * absent.unsqueeze(1)).sum(-1)


# Per task row, the (leaf, object) pairs whose context is 1: their relation rows (T, P, s), the
# object (T, P) and the slot `leaf * n_o + object` (T, P) of each, padded with zero rows.
ContextPairs = tuple[torch.Tensor, torch.Tensor, torch.Tensor]


def context_pairs(relation: torch.Tensor, context: torch.Tensor) -> ContextPairs | None:
    """`leaf_logit_by_pairs`' tables for every task row's terms (relation (T, L, n_o, s),
    context (T, L, n_o)); None where the context is not 0 or 1 (then only the whole table
    gives the same sums)."""
    if not bool(((context == 0) | (context == 1)).all()):
        return None
    n_rows, n_leaves, n_o, s = relation.shape
    involved = [torch.nonzero(context[r].reshape(-1)).flatten() for r in range(n_rows)]
    width = max(1, max(len(slots) for slots in involved))
    rows = relation.new_zeros(n_rows, width, s)
    objects = torch.zeros(n_rows, width, dtype=torch.long)
    slots = torch.zeros(n_rows, width, dtype=torch.long)
    for r, found in enumerate(involved):
        rows[r, : len(found)] = relation[r].reshape(n_leaves * n_o, s)[found]
        objects[r, : len(found)] = found % n_o
        slots[r, : len(found)] = found
    return rows, objects, slots


def leaf_logit_by_pairs(
    object_state: torch.Tensor,
    terms: LeafTerms,
    pairs: ContextPairs,
    involved_weight: torch.Tensor,
    absent_weight: torch.Tensor,
    is_class: torch.Tensor,
    n_o: int,
) -> torch.Tensor:
    """`leaf_logit_in_scene` to the bit for finite states (up to the sign of a zero), its
    context term from the involved pairs only.

    That term sums, per leaf and object, relation . state (over s) times the context, 0 or 1.
    Each pair's product and sum over s is the same operation on the same numbers as in the
    whole table; scattered into zeros, the sum over objects then adds the same values in the
    same places (where the whole table holds x * 0, this holds 0)."""
    relation_rows, objects, slots = pairs
    batch, n_leaves = terms[0].shape
    s = object_state.shape[-1]
    # Each pair's object state, as rows of the batch's flattened states (a copy either way;
    # index_select copies whole rows, 3x cheaper than a gather of every element).
    rows = objects + torch.arange(batch).unsqueeze(1) * object_state.shape[1]
    states = object_state.reshape(-1, s).index_select(0, rows.flatten()).view(batch, -1, s)
    dots = (relation_rows * states).sum(-1)  # (B, P); a padding pair: 0 into slot 0
    scores = object_state.new_zeros(batch, n_leaves * n_o).scatter_add_(1, slots, dots)
    return _leaf_logit(
        object_state, terms, scores.view(batch, n_leaves, n_o), involved_weight, absent_weight,
        is_class, n_o,
    )  # fmt: skip


class BranchScorer(nn.Module):
    """One score per branch, linear in what the branch is about, by kind of branch.

    Kinds: a single leaf (one kind per primitive action: every `move_to` branch is scored
    alike, whichever object it is about), an empty branch, a subtree among subtrees, a
    subtree beside a leaf or an empty branch (e.g. "the plan, or fail"). Per kind, the score is

        softplus(a_k) . feasibility + b_k * distance + w_k . subject's state + c_k

    - feasibility: the log-odds and the log-probability that the branch subtree can be
      carried out; their weights are kept positive, since a branch that cannot be carried
      out is never the better choice;
    - distance: from the branch's first-leaf object to where the agent is now, a learnt
      convex mix (shared by all kinds) over "the object of the most recent leaf with
      action a" for every primitive action a, and the agent's start;
    - the subject (single-leaf branches only): the branch's first-leaf object, or where
      that is no scene object (as `water` in pour_away(water)) the object of the previous
      leaf; its state is its present flag and attribute one-hots;
    - an empty branch ("do nothing") is the baseline: its score is its bias alone, so that
      what it means is never mixed across or-nodes.

    `hidden > 0` adds a small MLP on the same inputs for interactions a linear score cannot
    express; `config.architecture.lstm_in_scorer` adds a per-kind linear read of the LSTM state h_t.
    """

    def __init__(self, tables: GraphTables, state_dim: int, config: AOGLSTMConfig) -> None:
        super().__init__()
        n_a = tables.n_actions
        self.n_a = n_a
        self.n_kinds = n_a + 4  # leaf kinds per action, empty, 2 subtree kinds, padding
        self.dim = state_dim
        self.weights = nn.Embedding(self.n_kinds, self.dim)
        self.feasible = nn.Embedding(self.n_kinds, 2)
        self.distance = nn.Embedding(self.n_kinds, 1)
        self.bias = nn.Embedding(self.n_kinds, 1)
        self.where = nn.Parameter(torch.zeros(n_a + 1))  # logits over the position slots
        nn.init.normal_(self.weights.weight, std=0.01)
        nn.init.zeros_(self.feasible.weight)
        nn.init.zeros_(self.distance.weight)
        nn.init.zeros_(self.bias.weight)
        self.lstm = None
        if config.architecture.lstm_in_scorer:
            self.lstm = nn.Embedding(self.n_kinds, config.architecture.hidden)
            nn.init.normal_(self.lstm.weight, std=0.01)
        self.mlp = None
        if config.architecture.scorer_hidden > 0:
            self.mlp = nn.Sequential(
                nn.Linear(self.dim + 3 + self.n_kinds, config.architecture.scorer_hidden),
                nn.ReLU(),
                nn.Dropout(config.architecture.dropout),
                nn.Linear(config.architecture.scorer_hidden, 1),
            )

    def l1(self) -> torch.Tensor:
        # Not the few distance weights (one per kind): L1 there only blunts comparisons.
        return self.weights.weight.abs().sum()

    def kinds(self, branch_kind: torch.Tensor, first_action: torch.Tensor) -> torch.Tensor:
        return branch_kinds(branch_kind, first_action, self.n_a)

    def forward(
        self,
        feasible: torch.Tensor,
        distances: torch.Tensor,
        x: torch.Tensor,
        kind: torch.Tensor,
        h: torch.Tensor | None = None,
    ) -> torch.Tensor:
        # feasible: (..., 2); distances: (..., n_a + 1); x: (..., dim); kind: (...) -> (...)
        score, feasible, now, x, inputs = planning_version(linear_branch_score)(
            feasible,
            distances,
            x,
            kind,
            self.feasible.weight,
            self.distance.weight,
            self.weights.weight,
            self.bias.weight,
            self.where,
            self.n_a,
        )
        if self.lstm is not None and h is not None:
            score = score + (self.lstm(kind) * h).sum(-1)
        if self.mlp is not None:
            onehot = F.one_hot(kind, self.n_kinds).to(x.dtype)
            extra = torch.cat([feasible * inputs.unsqueeze(-1), now.unsqueeze(-1), x, onehot], -1)
            score = score + self.mlp(extra).squeeze(-1)
        return score


# The parse-state tables that `branch_inputs` reads, in its argument order.
BRANCH_TABLES = (
    "branch_node",
    "first_object",
    "last_object",
    "last_leaf_object",
    "branch_kind",
    "first_action",
    "n_branches",
)


def branch_kinds(branch_kind: torch.Tensor, first_action: torch.Tensor, n_a: int) -> torch.Tensor:
    """`BranchScorer`'s kind of each branch: its first leaf's action, or empty / subtree."""
    leaf_kind = first_action.clamp(max=n_a - 1)
    return torch.where(branch_kind == 0, leaf_kind, n_a + branch_kind - 1)


def linear_branch_score(
    feasible: torch.Tensor,
    distances: torch.Tensor,
    x: torch.Tensor,
    kind: torch.Tensor,
    feasible_weight: torch.Tensor,
    distance_weight: torch.Tensor,
    state_weight: torch.Tensor,
    bias_weight: torch.Tensor,
    where: torch.Tensor,
    n_a: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """`BranchScorer`'s linear score (...) as a function of its weights, and the inputs as it
    read them (feasibility, distance now, subject state, whether it reads any), which the
    optional MLP reads too."""
    inputs = kind != n_a  # empty branches read nothing
    now = (distances * where.softmax(0)).sum(-1) * inputs  # (...)
    # A subtree is weighed by whether it can be carried out and how far away it starts,
    # not by its first object's state directly: that way what source choices teach
    # about an object's state has to go through feasibility, which the root's
    # "plan or fail" of every task (unseen ones too) reads.
    x = x * (kind < n_a).unsqueeze(-1)
    # Alternatives that can all be carried out are compared on the rest: among subtrees,
    # feasibility enters only as the log-probability, which saturates at 0.
    among = kind == n_a + 1
    feasible = torch.stack([feasible[..., 0] * ~among, feasible[..., 1]], dim=-1)
    # Whether to take an optional single step is not a question of whether it can be
    # taken: single-leaf branches read no feasibility, so that the leaf model learns
    # "can be carried out" from plan-or-fail and source choices only.
    subtree = kind > n_a
    score = (F.softplus(torch.embedding(feasible_weight, kind)) * feasible).sum(-1) * subtree
    score = score + torch.embedding(distance_weight, kind).squeeze(-1) * now
    score = score + (torch.embedding(state_weight, kind) * x).sum(-1)
    score = score + torch.embedding(bias_weight, kind).squeeze(-1)
    return score, feasible, now, x, inputs
