"""The parts of our Action-LSTM (ml.models.action_lstm_ours), all relational:

- `ObjectTokens`: every scene object (and the agent) as a token: its row, its distances to
  every other token, which token it is; encoded and pooled.
- `CandidateScorer`: a score for each atomic action of the AOGs (and stop) at every step.
- `Feasibility`: soft-logic feasibility of the task's graph, from its leaves up.
- `track_plan`: where the plan has been (the object of each primitive action's last step).

Generic: they read the vocabulary, the scene, the AOGs' structure and the plan so far.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.aog import AtomicAction
from ml.domain.vocabulary import TASK_FAIL
from ml.encode.graphs import GraphTables
from ml.encode.plans import ModelSpec
from ml.models.aog_logic import aggregate_feasibility

if TYPE_CHECKING:
    from ml.models.config import ActionLSTMConfig

NEG = -1e9  # the score of an atomic action a model cannot produce


def candidate_ids(spec: ModelSpec) -> tuple[list[int], list[int], list[int]]:
    """Action, object and decoder-table ids of the candidates: the AOGs' atomic actions in
    spec order, then stop (action n_actions, object n_objects, the table's stop column)."""
    index = spec.index
    actions, objects, table = [], [], []
    for text in spec.atomic_actions:
        atomic = AtomicAction.parse(text)
        actions.append(index.action_tokens.index(atomic.action))
        objects.append(index.object_tokens.index(atomic.object))
        table.append(index.id_of(atomic))
    actions.append(spec.n_actions)
    objects.append(spec.n_objects)
    table.append(index.stop)
    return actions, objects, table


class ObjectTokens(nn.Module):
    """Each scene object (features + relations) as a token; masked mean/max pooled."""

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec) -> None:
        super().__init__()
        d = config.architecture.object_hidden
        self.encode = nn.Sequential(
            nn.Linear(spec.object_dim, d), nn.ReLU(), nn.Linear(d, d), nn.ReLU()
        )

    def forward(self, features: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        mask = features["object_mask"]  # (batch, K) bool; the agent token is always there
        tokens = self.encode(features["objects"]) * mask[..., None]  # (batch, K, d)
        mean = tokens.sum(dim=1) / mask.sum(dim=1, keepdim=True).clamp(min=1)
        peak = tokens.masked_fill(~mask[..., None], NEG).amax(dim=1)
        return tokens, torch.cat([mean, peak], dim=-1)  # (batch, K, d), (batch, 2d)


class CandidateScorer(nn.Module):
    """A score for every candidate atomic action at every step (see the module doc).

    The first layer is split by what its inputs vary over — per candidate and sample
    (`prepare`), per step, per candidate and step (the relations) — so that the (batch,
    steps, candidates) grid only ever sees a small sum and the second layer.
    """

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec) -> None:
        super().__init__()
        actions, objects, table = candidate_ids(spec)
        self.register_buffer("cand_action", torch.tensor(actions), persistent=False)
        self.register_buffer("cand_object", torch.tensor(objects), persistent=False)
        self.register_buffer("cand_table", torch.tensor(table), persistent=False)
        self.n_actions = spec.n_actions
        self.distance_scale = config.architecture.distance_scale
        self.absent_distance = config.architecture.absent_distance
        e, d, att = (
            config.architecture.embed_dim,
            config.architecture.scorer_hidden,
            config.architecture.object_hidden,
        )
        self.action_emb = nn.Embedding(spec.n_actions + 1, e)
        self.object_emb = nn.Embedding(spec.n_objects + 1, e)
        self.query = nn.Linear(2 * e, att)
        self.key = nn.Linear(att, att)
        self.value = nn.Linear(att, att)
        # candidate: embeddings, its object's scene row, its distance to the agent's start,
        # the attention read-out
        self.static = nn.Linear(2 * e + spec.row_dim + 1 + att, d)
        # step: h_t, which primitive actions occurred, the previous step's object's row
        self.dynamic = nn.Linear(config.architecture.hidden + spec.n_actions + spec.row_dim, d)
        # candidate x step: distances to the object of each action's most recent step, and
        # the same for the object of the leaf before it in the graph, with that object's row
        self.relation = nn.Linear(spec.n_actions, d, bias=False)
        self.context_relation = nn.Linear(spec.n_actions, d, bias=False)
        self.context_row = nn.Linear(spec.row_dim + e, d, bias=False)
        # candidate x step: how much farther than the nearest allowed alternative it is
        self.margin = nn.Linear(spec.n_actions, d, bias=False)
        self.out = nn.Sequential(nn.ReLU(), nn.Linear(d, d), nn.ReLU(), nn.Linear(d, 1))

    def geometry(self, features: dict[str, Any]) -> torch.Tensor:
        """(batch, K, K) the distances the scorer reads: scaled up, since decisions turn on a
        few hundredths of the image and a small first layer only resolves them at a larger
        scale; an absent object far away rather than at distance 0 (where the scene tensors
        put it), unless absent_distance is 0. The agent (the last token) is always there."""
        distances = features["distances"]
        if self.absent_distance > 0:
            present = features["rows"][..., 0] > 0  # each row's present flag
            present = torch.cat([present[:, :-1], present.new_ones(present.shape[0], 1)], 1)
            both = present[:, :, None] & present[:, None, :]
            distances = torch.where(both, distances, distances.new_tensor(self.absent_distance))
        return distances * self.distance_scale if self.distance_scale != 1 else distances

    def prepare(self, tokens: torch.Tensor, features: dict[str, torch.Tensor]) -> Any:
        batch = tokens.shape[0]
        emb = torch.cat([self.action_emb(self.cand_action), self.object_emb(self.cand_object)], -1)
        q = self.query(emb)  # (J, att)
        k, v = self.key(tokens), self.value(tokens)  # (batch, K, att)
        weights = torch.einsum("ja,bka->bjk", q, k) / math.sqrt(q.shape[-1])
        weights = weights.masked_fill(~features["object_mask"][:, None, :], NEG).softmax(-1)
        read = torch.einsum("bjk,bka->bja", weights, v)  # (batch, J, att)
        rows = features["rows"][:, self.cand_object]  # (batch, J, row_dim)
        dist = self.geometry(features)[:, self.cand_object]  # (batch, J, K); column K-1 = agent
        static = self.static(
            torch.cat([emb.expand(batch, *emb.shape), rows, dist[..., -1:], read], dim=-1)
        )  # (batch, J, d)
        # Per token, its part of context_row (which token is a candidate's graph context
        # changes per step; the projection of each token does not): a gather per step.
        tokens_k = features["rows"].shape[1]
        ids = torch.arange(tokens_k).clamp(max=self.object_emb.num_embeddings - 1)
        ctx_proj = self.context_row(
            torch.cat([features["rows"], self.object_emb(ids).expand(batch, tokens_k, -1)], -1)
        )  # (batch, K, d)
        present = features["rows"][:, self.cand_object, 0] > 0  # (batch, J)
        return static, dist, ctx_proj, present

    def forward(
        self,
        prepared: Any,
        h: torch.Tensor,
        last_object: torch.Tensor,
        has_action: torch.Tensor,
        prev_rows: torch.Tensor,
        graph_context: torch.Tensor,
        allowed: torch.Tensor,
        features: dict[str, Any],
    ) -> torch.Tensor:
        """h (batch, T, hidden), last_object/has_action (batch, T, n_actions), prev_rows
        (batch, T, row_dim), graph_context (batch, T, J) objects, allowed (batch, T, J) ->
        scores (batch, T, J)."""
        static, dist, ctx_proj, present = prepared
        batch, steps = h.shape[:2]
        n_cand, n_cols = dist.shape[1], dist.shape[2]
        dynamic = self.dynamic(torch.cat([h, has_action, prev_rows], dim=-1))  # (batch, T, d)
        index = last_object[:, :, None, :].expand(batch, steps, n_cand, self.n_actions)
        rel = dist[:, None].expand(batch, steps, n_cand, n_cols).gather(3, index)
        # The graph context's object: its row and its distances to where the plan has been.
        distances = self.geometry(features)  # (batch, K, K)
        flat = graph_context.reshape(batch, steps * n_cand)
        ctx_dist = distances.gather(1, flat[..., None].expand(*flat.shape, n_cols))
        ctx_dist = ctx_dist.view(batch, steps, n_cand, n_cols).gather(3, index)
        ctx_row = ctx_proj.gather(1, flat[..., None].expand(*flat.shape, ctx_proj.shape[2]))
        # Alternatives compete: each candidate's distances minus the smallest among the
        # allowed candidates whose object is in the scene (the nearer of two sources...).
        rivals = allowed & present[:, None, :]
        # none of the allowed has its object in the scene: the allowed compete as they are
        rivals = torch.where(rivals.any(dim=-1, keepdim=True), rivals, allowed)
        nearest = rel.masked_fill(~rivals[..., None], 1e3).amin(dim=2, keepdim=True)
        # relation, context_relation and margin are bias-free linears of distance vectors:
        # one product over their concatenation is the same sum, in one pass.
        weight = torch.cat(
            [self.relation.weight, self.context_relation.weight, self.margin.weight], dim=1
        )
        relations = F.linear(torch.cat([rel, ctx_dist, rel - nearest], dim=-1), weight)
        z = (
            relations
            + ctx_row.view(batch, steps, n_cand, -1)
            + static[:, None]
            + dynamic[:, :, None]
        )  # (batch, T, J, d)
        return self.out(z).squeeze(-1)


def track_plan(
    prev_action: torch.Tensor, prev_object: torch.Tensor, n_actions: int, agent: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per step, from the inputs so far: the object of each primitive action's most recent
    step (`agent` where it has not occurred) and whether it occurred; (batch, T, n_actions)."""
    batch, steps = prev_action.shape
    # One scratch column takes the start token's writes.
    last = prev_action.new_full((batch, n_actions + 1), agent)
    has = torch.zeros(batch, n_actions + 1)
    lasts, hases = [], []
    for t in range(steps):
        a = prev_action[:, t : t + 1]
        last = last.scatter(1, a, prev_object[:, t : t + 1])
        has = has.scatter(1, a, 1.0)
        lasts.append(last[:, :n_actions])
        hases.append(has[:, :n_actions])
    return torch.stack(lasts, 1), torch.stack(hases, 1)


class Feasibility(nn.Module):
    """Soft-logic feasibility of each sample's task graph, from its leaves up.

    Returns (batch,) the log-odds that some branch of the root other than task_fail can be
    carried out. Built from the domain's graphs (their leaves and structure), nothing else.
    """

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any) -> None:
        super().__init__()
        self.tables = GraphTables(domain)
        for name, value in self.tables.tensors().items():
            self.register_buffer(f"g_{name}", value, persistent=False)
        # Per task row: the root's branches that are not the task_fail leaf (pad: FALSE).
        false_col = self.tables.n_nodes + 1
        branches = []
        for name in self.tables.task_names:
            aog = domain.tasks[name].aog
            kids = [
                c
                for c in aog.nodes[0].children
                if not (aog.nodes[c].atomic is not None and aog.nodes[c].atomic.action == TASK_FAIL)
            ] or [false_col]
            branches.append(kids)
        width = max(len(b) for b in branches)
        table = [b + [false_col] * (width - len(b)) for b in branches]
        self.register_buffer("plan_branches", torch.tensor(table), persistent=False)
        e, d = config.architecture.embed_dim, config.architecture.scorer_hidden
        self.action_emb = nn.Embedding(spec.n_actions + 1, e)
        self.object_emb = nn.Embedding(spec.n_objects + 1, e)
        self.leaf = nn.Sequential(
            nn.Linear(3 * e + 2 * spec.row_dim, d),
            nn.ReLU(),
            nn.Linear(d, d),
            nn.ReLU(),
            nn.Linear(d, 1),
        )

    def forward(self, features: dict[str, torch.Tensor]) -> torch.Tensor:
        rows = features["task_row"]  # (batch,)
        actions = self.g_leaf_action[rows]  # (batch, L); padding = n_actions
        objects = self.g_leaf_object[rows]  # padding = n_objects = the agent's (zero) row
        # The previous leaf in the graph's order: where the leaf's inputs usually come from.
        previous = torch.cat(
            [torch.full_like(objects[:, :1], self.object_emb.num_embeddings - 1), objects[:, :-1]],
            dim=1,
        )
        scene = features["rows"]  # (batch, K, row_dim)
        gather = lambda idx: scene.gather(1, idx[..., None].expand(*idx.shape, scene.shape[2]))  # noqa: E731
        x = torch.cat(
            [
                self.action_emb(actions),
                self.object_emb(objects),
                self.object_emb(previous),
                gather(objects),
                gather(previous),
            ],
            dim=-1,
        )  # (batch, L, in)
        logit = self.leaf(x).squeeze(-1)  # (batch, L)
        buffers = {name: getattr(self, f"g_{name}") for name in self.tables.tensors()}
        odds = aggregate_feasibility(self.tables, buffers, rows, logit)  # (batch, nodes + 2)
        return odds.gather(1, self.plan_branches[rows]).amax(dim=1)
