"""Our AOG-LSTM: each branch scored from what the decision is about; the LSTM optional.

The same inputs any domain has (ml.encode), the paper's LSTM kept only as an option
(`lstm_in_scorer`):

- leaf feasibility: per leaf of the task's graph, a logistic model of whether it can be
  carried out, over its object's state (present + attribute one-hots), the states of the
  objects the plan surely involves before it, and the atomic actions that surely precede
  it; an object the scene lacks blocks the steps that involve it (a learnt weight that
  starts there). Soft logic over the AOG turns leaves into subtrees: and = all children
  (product), or = any branch (noisy-or), the graph's own semantics (ml.models.aog_logic).
- branch score: linear per kind of branch (a single leaf, one kind per primitive action; an
  empty branch; a subtree), in the subtree's feasibility (a positive weight), the distance
  from the branch's first-leaf object to where the agent is now (a learnt pointer over
  "the object of the most recent leaf with action a"), and the state of the object the
  branch is about. L1 keeps these sparse, so one distance or one attribute decides.

Any number of branches works (the score is per branch, masked to the ones an or-node has),
and an unseen task built from the same pieces is scored the same way. Nothing in it knows
the household domain: no threshold, no attribute, no object is named in the code. Its two
parts are in ml.models.aog_scores; batches, teacher forcing and decoding are the paper's
model's (ml.models.aog_lstm).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from ml.domain.domain import Domain
from ml.encode.parses import AOGBatch
from ml.encode.scenes import SceneTensors, branch_distances
from ml.models.aog_logic import aggregate_feasibility
from ml.models.aog_lstm import AOGLSTM, NEG_INF
from ml.models.aog_scores import BRANCH_TABLES, BranchScorer, LeafFeasibility, branch_kinds
from ml.models.aog_task_scores import TaskBranchTerms, task_branch_logits
from ml.models.config import AOGLSTMConfig
from ml.models.scripting import planning_version

DISTANCE_SCALE = 10.0
ABSENT_DISTANCE = 2.0  # farther than any two points of the image


class AOGLSTMOurs(AOGLSTM):
    """Branch scores from leaf feasibility, distances and object states (see the module doc)."""

    kind = "aog_lstm_ours"

    def _make_scorer(self, config: AOGLSTMConfig, domain: Domain) -> None:
        # The object rows' present flag and attribute one-hots (not the boxes: where an object
        # is matters through distances only).
        self.state_dim = domain.vocabulary.state_dim
        classes = set(domain.vocabulary.class_names)
        is_class = torch.tensor(
            [o in classes for o in domain.vocabulary.object_tokens], dtype=torch.float32
        )
        self.feasibility = LeafFeasibility(self.tables, self.state_dim, is_class)
        self.scorer = BranchScorer(self.tables, self.state_dim, config)
        self._task_terms = TaskBranchTerms()

    @property
    def uses_lstm(self) -> bool:
        return self.config.architecture.lstm_in_scorer  # without it, no unused LSTM weights

    def begin(self, batch: AOGBatch) -> dict[str, Any]:
        """Per-sample context computed once: the subtree feasibility (and h0, c0)."""
        ctx = super().begin(batch)
        objects = batch.scenes.objects[..., : self.state_dim]  # (B, n, s)
        state = torch.cat([objects, objects.new_zeros(len(batch), 1, self.state_dim)], 1)
        rows = batch.rows
        tables = self._buffers  # the graph tables, without nn.Module.__getattr__ per name
        leaves = (tables["leaf_action"], tables["leaf_object"])
        leaves += (tables["leaf_preceding"], tables["leaf_context"])
        if torch.is_grad_enabled():
            logit = self.feasibility(state, *(t[rows] for t in leaves))  # (B, L)
        else:
            logit = self.feasibility.planned(state, rows.tolist(), *leaves)
        ctx["feasibility"] = aggregate_feasibility(self.tables, tables, rows, logit)
        ctx["object_state"] = state
        return ctx

    def _scores(
        self, ctx: dict[str, Any], states: torch.Tensor, h: torch.Tensor | None
    ) -> torch.Tensor:
        """Branch logits (B, T, n_b) for states (B, T) and LSTM outputs h (B, T, hidden)."""
        if h is None and self.scorer.mlp is None and not torch.is_grad_enabled():
            # Planning one scene over its task's states: the task-only half is cached.
            rows = ctx["rows"]
            terms = None
            if len(rows) == 1:
                terms = self._task_terms.get(self, int(rows[0]), states)
            if terms is not None:
                scenes: SceneTensors = ctx["scenes"]
                return planning_version(task_branch_logits)(
                    ctx["feasibility"],
                    ctx["object_state"],
                    scenes.distances,
                    scenes.present,
                    terms,
                    self.max_branches,
                    ABSENT_DISTANCE,
                    DISTANCE_SCALE,
                    NEG_INF,
                )
        table = self.states.tensors()
        scenes: SceneTensors = ctx["scenes"]
        feasible, dist, x, kind, valid = planning_version(branch_inputs)(
            ctx["feasibility"],
            ctx["object_state"],
            scenes.distances,
            scenes.present,
            states,
            *(table[name] for name in BRANCH_TABLES),
            self.max_branches,
            self.scorer.n_a,
        )
        hidden = None
        if h is not None:
            hidden = self.dropout(h).unsqueeze(2).expand(-1, -1, self.max_branches, -1)
        logits = self.scorer(feasible, dist, x, kind, hidden)  # (B, T, n_b)
        return logits.masked_fill(~valid, NEG_INF)

    def l1_penalty(self) -> torch.Tensor:
        """The weighted sums of |w| over the linear parts: most decisions turn on one or two
        inputs, and a sparse score finds which. (Without it, an attribute that happens to
        separate a few training cases shifts a distance threshold by a few hundredths:
        exactly the margin the benchmark's decisions keep.)"""
        config = self.config
        return (
            config.training.l1 * self.feasibility.l1()
            + config.training.l1_scorer * self.scorer.l1()
        )


def branch_inputs(
    feasibility: torch.Tensor,
    object_state: torch.Tensor,
    distances: torch.Tensor,
    present: torch.Tensor,
    states: torch.Tensor,
    branch_node: torch.Tensor,
    first_object_of: torch.Tensor,
    last_object_of: torch.Tensor,
    last_leaf_object_of: torch.Tensor,
    branch_kind: torch.Tensor,
    first_action: torch.Tensor,
    n_branches: torch.Tensor,
    n_b: int,
    n_a: int,
    absent_distance: float = ABSENT_DISTANCE,
    distance_scale: float = DISTANCE_SCALE,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """What the branch scorer reads at the or-nodes of parse states (B, T): feasibility
    (B, T, n_b, 2), distances (B, T, n_b, n_a + 1), the subject's state (B, T, n_b, s), the
    kind (B, T, n_b), and which branch slots the or-nodes have (B, T, n_b).

    The tables (branch_node ... n_branches) are the parse states' (`ParseStates.tensors()`),
    indexed by state; a function of tensors, so that planning can run it as TorchScript."""
    batch, steps = states.shape
    s = object_state.shape[-1]
    valid = torch.arange(n_b) < n_branches[states].unsqueeze(-1)  # (B, T, n_b)
    nodes = branch_node[states].view(batch, -1)  # (B, T * n_b)
    feasible = feasibility.gather(1, nodes).view(batch, steps, n_b, 1)
    # As log-odds and as a log-probability: the latter saturates at 0 for what can surely
    # be done, so that two feasible alternatives can be compared on the rest (distance)
    # rather than on how sure the model is of each.
    feasible = torch.cat([feasible.clamp(-15, 15), F.logsigmoid(feasible).clamp(min=-15)], -1)
    feasible = feasible / 5  # to the scale of the other inputs
    first_object = first_object_of[states]  # (B, T, n_b)
    last_object = last_object_of[states]  # (B, T, n_a)
    # Each scene repeated for its T steps, batch-major: (B * T, n + 1, n + 1).
    repeated = distances.unsqueeze(1).expand(-1, steps, -1, -1).flatten(0, 1)
    dist = branch_distances(repeated, first_object.flatten(0, 1), last_object.flatten(0, 1)).view(
        batch, steps, n_b, -1
    )  # (B, T, n_b, n_a + 1)
    # Decisions turn on differences of a few hundredths of the image: scale distances up
    # so that a linear score reaches a confident margin with weights of moderate size.
    # An absent object is far away, not at distance 0 (the scene tensors' convention).
    seen = present.gather(1, first_object.flatten(1).clamp(max=present.shape[1] - 1))
    dist = torch.where(seen.view(batch, steps, n_b, 1), dist, absent_distance)
    dist = dist * distance_scale
    # The state of what the branch is about: its first leaf's object, or, where that is
    # no scene object (pour_away(water)), the object the plan touched last.
    first_state = object_state.gather(1, first_object.view(batch, -1, 1).expand(-1, -1, s))
    first_state = first_state.view(batch, steps, n_b, s)
    previous = last_leaf_object_of[states]  # (B, T)
    prev_state = object_state.gather(1, previous.unsqueeze(-1).expand(-1, -1, s))  # (B, T, s)
    in_scene = first_state[..., :1] > 0  # the present flag
    x = torch.where(in_scene, first_state, prev_state.unsqueeze(2))  # (B, T, n_b, s)
    kind = branch_kinds(branch_kind[states], first_action[states], n_a)
    return feasible, dist, x, kind, valid
