"""Our Action-LSTM: the paper's backbone (ml.models.action_lstm) plus what its features leave
for the LSTM to find alone, all of it generic:

- every object as a token of its own (its scene row, its distances to the agent and to every
  other object, which token it is), encoded and pooled into h0; the rows that the tokens,
  the candidate scorer and feasibility read hold an object's state (present + attributes)
  but not its box (`scene_boxes`): where it is reaches them as distances only, so that
  other box sizes and layouts do not move their inputs;
- as LSTM input, besides the one-hots, the previous step's object's distances to every token;
- a candidate scorer: every atomic action that occurs in some AOG (and stop) is scored at
  every step from its action and object embeddings, its object's scene row, an attention
  read-out from the candidate over the object tokens, h_t, which primitive actions the plan
  has done, and the distances from the candidate's object to the object of the most recent
  step of each primitive action ("where the plan has been"); and the same for the candidate's
  graph context: the object of the leaf before it in the task's AOG (what a pour_into(cup)
  pours from), read off the prefix automaton; and how much farther the candidate's object
  is than the nearest object among the other allowed candidates (alternatives compete, as
  two water sources do). Those distances are scaled up (`distance_scale`, the AOG-LSTM's
  10) and an absent object's are far (`absent_distance`), as our AOG-LSTM reads them.
  Its score joins the two heads' logits into one distribution over atomic actions;
- feasibility from the AOG's own logic: every leaf of the task's graph gets a "can be done"
  logit from its action, its object's scene row and the previous leaf's object's row;
  and-nodes need all children, or-nodes any (ml.models.aog_logic); the best non-fail branch
  of the root then argues against task_fail;
- grammar-aware training: that distribution is normalised over the atomic actions the task's
  AOG allows at each step of the annotated plan (the prefix automaton of ml.decode), exactly
  the choice constrained decoding makes; eq. 7's loss on the two heads is kept beside it, and
  a share (`free_loss`) of the same loss over every candidate, which greedy decoding reads.

Nothing in it knows the household domain. Its parts are in ml.models.relational.

`forward` returns ((action_logits, object_logits, candidate_logits (batch, T, J)), loss);
the decoders (ml.decode) use `begin`/`step`.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.plans import IGNORE, ModelSpec
from ml.models.action_lstm import ActionLSTM, SceneTaskEncoder
from ml.models.config import ActionLSTMConfig
from ml.models.relational import (
    NEG,
    CandidateScorer,
    Feasibility,
    ObjectTokens,
    candidate_ids,
    track_plan,
)


class ActionLSTMOurs(ActionLSTM):
    """The Action-LSTM with object tokens, a candidate scorer and AOG feasibility."""

    kind = "action_lstm_ours"

    def _build(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any) -> None:
        """The layers, in the order their weights are drawn from the seed."""
        if spec.object_dim <= 0:
            raise ValueError(f"{self.kind} needs object tokens: spec.object_dim is 0")
        if domain is None:
            raise ValueError(f"{self.kind} needs the domain (its task graphs)")
        # 1 over an object's state (present + attribute one-hots) and past its row, 0 over the
        # row's box and centre: what `scene_boxes: false` keeps of each object's features.
        keep = torch.ones(spec.object_dim)
        keep[domain.vocabulary.state_dim : spec.row_dim] = 0.0
        self.register_buffer("state_columns", keep, persistent=False)
        self.objects = ObjectTokens(config, spec)
        self.encoder = SceneTaskEncoder(config, spec, 2 * config.architecture.object_hidden)
        # Each step also reads the previous object's distances to every token (the start
        # token's row is the agent's): where the plan just was, relative to everything else.
        n_in = self.n_in_actions + self.n_in_objects + spec.n_slots
        self.rnn = self._make_rnn(n_in, config.architecture.hidden)
        self.drop = nn.Dropout(config.architecture.dropout)
        self._make_heads(config.architecture.hidden)
        self.candidates = CandidateScorer(config, spec)
        self.feasibility = Feasibility(config, spec, domain)
        # How strongly the root's feasibility argues against task_fail (learned).
        self.fail_weight = nn.Parameter(torch.tensor([1.0, 0.0]))
        is_fail = [a == spec.action_tokens.index("task_fail") for a in candidate_ids(spec)[0]]
        self.register_buffer("fail_candidate", torch.tensor(is_fail), persistent=False)

    def _context(self, features: dict[str, torch.Tensor]) -> dict[str, Any]:
        """h0 and what the inputs and the candidate scorer read per sample."""
        if not self.config.architecture.scene_boxes:
            features = self._without_boxes(features)
        tokens, pooled = self.objects(features)
        return {
            "h0": self.encoder(features, pooled),
            "distances": features["distances"],
            "rows": features["rows"],
            "prepared": self.candidates.prepare(tokens, features),
            "feasible": self.feasibility(features),  # (batch,) log-odds
        }

    def _without_boxes(self, features: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The features with every box and centre column of the object rows at 0: boxes
        change with the objects' sizes and positions with the layout, while the decisions
        turn on distances (given apart) and states. (f^I keeps them: h0 is the paper's.)"""
        keep = self.state_columns
        return {
            **features,
            "rows": features["rows"] * keep[: self.spec.row_dim],
            "objects": features["objects"] * keep,
        }

    def _inputs(
        self, prev_action: torch.Tensor, prev_object: torch.Tensor, context: dict[str, Any]
    ) -> torch.Tensor:
        one_hots = super()._inputs(prev_action, prev_object, context)
        distances = context["distances"]  # (batch, K, K); row n_objects = the agent
        index = prev_object[..., None].expand(*prev_object.shape, distances.shape[2])
        return torch.cat([one_hots, distances.gather(1, index)], dim=-1)  # (batch, steps, n_in)

    def _candidate_logits(
        self,
        context: dict[str, Any],
        out: torch.Tensor,
        logits: tuple[torch.Tensor, ...],
        last: torch.Tensor,
        has: torch.Tensor,
        prev_object: torch.Tensor,
        graph_context: torch.Tensor,
        allowed: torch.Tensor,
        select: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(batch, T, J): the candidate scores plus the two heads' logits of its parts; with
        `select` (batch, M) only those candidates, (batch, T, M)."""
        rows = context["rows"]
        prev_rows = rows.gather(1, prev_object[..., None].expand(*prev_object.shape, rows.shape[2]))
        prepared = context["prepared"]
        cand_action, cand_object = self.candidates.cand_action, self.candidates.cand_object
        is_fail = self.fail_candidate
        if select is not None:  # score only the selected candidates: per sample, gather
            static, dist, ctx_proj, present = prepared
            pick = lambda t: t.gather(1, select[..., None].expand(*select.shape, t.shape[2]))  # noqa: E731
            prepared = (pick(static), pick(dist), ctx_proj, present.gather(1, select))
            graph_context = graph_context.gather(
                2, select[:, None].expand_as(graph_context[..., : select.shape[1]])
            )
            allowed = allowed.gather(2, select[:, None].expand_as(allowed[..., : select.shape[1]]))
            cand_action, cand_object, is_fail = (
                cand_action[select],
                cand_object[select],
                is_fail[select][:, None, :],  # (batch, 1, M)
            )
        scores = self.candidates(
            prepared, out, last, has, prev_rows, graph_context, allowed, context
        )
        scale, bias = self.fail_weight
        against = (bias - scale * context["feasible"])[:, None, None]  # (batch, 1, 1)
        scores = scores + torch.where(is_fail, against, torch.zeros_like(against))
        if select is None:
            return scores + logits[0][..., cand_action] + logits[1][..., cand_object]
        steps = logits[0].shape[1]
        heads = logits[0].gather(2, cand_action[:, None].expand(-1, steps, -1)) + logits[1].gather(
            2, cand_object[:, None].expand(-1, steps, -1)
        )
        return scores + heads

    def _graph(
        self, graph: dict[str, torch.Tensor] | None, shape: tuple[int, ...]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per candidate (shape + (J,)): the object of the leaf before it in the task's graph
        (the agent slot where unknown) and whether the graph allows it (all where unknown)."""
        n_cand = len(self.candidates.cand_table)
        if graph is None:
            return (
                torch.full((*shape, n_cand), self.spec.n_objects, dtype=torch.long),
                torch.ones((*shape, n_cand), dtype=torch.bool),
            )
        return graph["context_object"], graph["allowed"]

    def forward(
        self, batch: dict[str, torch.Tensor], targets: dict[str, torch.Tensor] | None = None
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
        """Teacher forcing: `batch` holds the features, prev_action/prev_object (batch, T)
        (start token first) and, from the automaton, `allowed` and `context_object`
        (batch, T, J); `targets` action/object/atomic (batch, T), IGNORE where padded."""
        context, out = self._teacher_forced(batch)
        logits = self._logits(out)
        prev_a, prev_o = batch["prev_action"], batch["prev_object"]
        last, has = track_plan(prev_a, prev_o, self.spec.n_actions, self.spec.n_objects)
        known = "context_object" in batch and "allowed" in batch
        graph_context, allowed = self._graph(batch if known else None, tuple(prev_a.shape))
        joint = self._candidate_logits(
            context, out, logits, last, has, prev_o, graph_context, allowed
        )
        logits = (*logits, joint)
        if targets is None:
            return logits, None
        # Grammar-aware: the candidates' distribution normalised over what the task's AOG
        # allows at each step, beside eq. 7's loss on the two heads; and a share of the loss
        # over every candidate, so that greedy decoding (no grammar) reads trained scores.
        free = self.config.training.free_loss
        free_loss = (
            F.cross_entropy(joint.flatten(0, 1), targets["atomic"].flatten(), ignore_index=IGNORE)
            if free > 0
            else joint.new_zeros(())
        )
        allowed = batch.get("allowed")
        joint = joint if allowed is None else joint.masked_fill(~allowed, NEG)
        if "soft" in targets:  # distillation: the teacher's distribution (ml.distill)
            soft = targets["soft"]  # (batch, T, J), zero rows where padded
            nll = -(soft * joint.log_softmax(-1)).sum(-1)  # (batch, T)
            joint_loss = nll.sum() / (targets["atomic"] != IGNORE).sum().clamp(min=1)
        else:
            joint_loss = F.cross_entropy(
                joint.flatten(0, 1), targets["atomic"].flatten(), ignore_index=IGNORE
            )
        return logits, self._loss(logits, targets) + joint_loss + free * free_loss

    def begin(self, features: dict[str, torch.Tensor]) -> Any:
        rnn_state, context = super().begin(features)
        batch, n_a = context["h0"].shape[0], self.spec.n_actions
        last = torch.full((batch, n_a + 1), self.spec.n_objects, dtype=torch.long)
        return (rnn_state, context, (last, torch.zeros(batch, n_a + 1)))

    def step(
        self,
        state: Any,
        prev_action: torch.Tensor,
        prev_object: torch.Tensor,
        graph: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, Any]:
        rnn_state, context, tracked = state
        out, rnn_state = self._advance(rnn_state, prev_action, prev_object, context)
        logits = self._logits(out)
        last, has = tracked
        last = last.scatter(1, prev_action[:, None], prev_object[:, None])
        has = has.scatter(1, prev_action[:, None], 1.0)
        n_a = self.spec.n_actions
        cols = self.candidates.cand_table
        restrict = False
        if graph is not None:  # the decoder's automaton rows are over atomic ids: take ours
            restrict = bool(graph.get("restrict", False))
            graph = {k: v[:, cols] for k, v in graph.items() if k != "restrict"}
        graph_context, allowed = self._graph(graph, (prev_action.shape[0],))
        select = None
        if restrict:
            # Constrained decoding takes an allowed candidate: score only those (a few of
            # the J), the rest stay at NEG. The same numbers, a fraction of the work.
            width = max(1, int(allowed.sum(dim=1).max()))
            select = allowed.float().topk(width, dim=1).indices  # allowed ones first
        joint = self._candidate_logits(
            context,
            out,
            logits,
            last[:, None, :n_a],
            has[:, None, :n_a],
            prev_object[:, None],
            graph_context[:, None],
            allowed[:, None],
            select,
        )[:, 0]  # (batch, J) or (batch, M)
        if select is not None:
            chosen = joint.masked_fill(~allowed.gather(1, select), NEG)
            joint = joint.new_full(allowed.shape, NEG).scatter(1, select, chosen)
        table = joint.new_full((joint.shape[0], self.spec.index.stop + 1), NEG)
        table = table.index_copy(1, self.candidates.cand_table, F.log_softmax(joint, dim=-1))
        return table, (rnn_state, context, (last, has))
