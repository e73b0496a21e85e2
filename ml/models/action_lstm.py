"""The Action-LSTM (paper eq. 5): predicts a task's atomic-action sequence from scene and task.

    f_IT = [relu(W_fI f^I), relu(W_fT f^T)];  h0 = W_hf f_IT (512-d);  c0 = 0
    [h_t, c_t] = LSTM(f^A_t, h_{t-1}, c_{t-1});  f^A_t = one-hot(a_{t-1}) ++ one-hot(o_{t-1})
    p(a_t) = softmax(W_ah h_t + b_a);  p(o_t) = softmax(W_oh h_t + b_o)

The first input is the start token, the last target the stop token (one extra class on each
head). Loss eq. 6-7: the negative log-likelihood of action and object at every step, averaged
over the steps of the batch (eq. 6 sums; the mean only rescales the learning rate).

variant "paper" is the above. variant "ours" keeps that backbone and adds what the paper's
features leave for the LSTM to find alone, all of it generic:

- every object as a token of its own (its scene row, its distances to the agent and to every
  other object, which token it is), encoded and pooled into h0;
- as LSTM input, besides the one-hots, the previous step's object's distances to every token;
- a candidate scorer: every atomic action that occurs in some AOG (and stop) is scored at
  every step from its action and object embeddings, its object's scene row, an attention
  read-out from the candidate over the object tokens, h_t, which primitive actions the plan
  has done, and the distances from the candidate's object to the object of the most recent
  step of each primitive action ("where the plan has been"); and the same for the candidate's
  graph context: the object of the leaf before it in the task's AOG (what a pour_into(cup)
  pours from), read off the prefix automaton; and how much farther the candidate's object
  is than the nearest object among the other allowed candidates (alternatives compete, as
  two water sources do). Its score joins the two heads' logits into one distribution over
  atomic actions;
- feasibility from the AOG's own logic: every leaf of the task's graph gets a "can be done"
  logit from its action, its object's scene row and the previous leaf's object's row; and-nodes
  need all children, or-nodes any (ml.models.aog_logic.aggregate_feasibility); the best non-fail
  branch of the root then argues against task_fail;
- grammar-aware training: that distribution is normalised over the atomic actions the task's
  AOG allows at each step of the annotated plan (the prefix automaton of ml.decode), exactly
  the choice constrained decoding makes; eq. 7's loss on the two heads is kept beside it.

Nothing in it knows the household domain.

Training and the decoders (ml.decode) use `forward` and `begin`/`step` respectively.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.plans import IGNORE, ModelSpec
from ml.models.relational import (
    NEG,
    CandidateScorer,
    Feasibility,
    ObjectTokens,
    candidate_ids,
    track_plan,
)

VARIANTS = ("paper", "ours")
OPTIMIZERS = ("sgd", "adam")


@dataclass(frozen=True)
class ActionLSTMConfig:
    """Model size and training schedule. The defaults are our best configuration (what the
    service trains); `ActionLSTMConfig.paper()` is the paper's: eq. 5 at 512, SGD with
    momentum 0.9, weight decay 5e-4, batch 40, lr 0.1, greedy decoding for selection.

    Ours is small on purpose: with 215 annotations, wider models (256, 512) reached lower
    validation accuracy in our runs (they overfit), and Adam at 3e-3 converges in tens of
    epochs where SGD needs hundreds."""

    variant: str = "ours"
    hidden: int = 64  # the LSTM (and h0) size; the paper: 512
    feature_hidden: int = 32  # each of relu(W_fI f^I), relu(W_fT f^T); the paper: 256
    object_hidden: int = 32  # "ours": object token size
    embed_dim: int = 16  # "ours": action and object embeddings of the candidate scorer
    scorer_hidden: int = 32  # "ours": the candidate scorer's MLP
    dropout: float = 0.1  # ours: chosen on a dev set (extra_train seed 1); the paper: 0
    # training
    epochs: int = 30
    batch_size: int = 32
    optimizer: str = "adam"
    lr: float = 3e-3
    momentum: float = 0.9  # sgd only
    weight_decay: float = 1e-4
    grad_clip: float = 5.0  # SGD at lr 0.1 on an LSTM diverges now and then without it
    # curriculum (eq. 6)
    curriculum: bool = True
    tau_start: float = 0.2
    tau_step: float = 0.2
    curriculum_k: int = 5  # the paper: 100 (with hundreds of epochs)
    # model selection on val: every `eval_every` epochs, with this decoder
    eval_every: int = 5
    select_decoder: str = "constrained"

    def __post_init__(self) -> None:
        problems = []
        if self.variant not in VARIANTS:
            problems.append(f"variant {self.variant!r} (allowed: {', '.join(VARIANTS)})")
        if self.optimizer not in OPTIMIZERS:
            problems.append(f"optimizer {self.optimizer!r} (allowed: {', '.join(OPTIMIZERS)})")
        if self.select_decoder not in ("greedy", "constrained"):
            problems.append(
                f"select_decoder {self.select_decoder!r} (allowed: greedy, constrained)"
            )
        for name in ("hidden", "feature_hidden", "object_hidden", "embed_dim", "scorer_hidden"):
            if getattr(self, name) < 1:
                problems.append(f"{name} {getattr(self, name)} (must be >= 1)")
        for name in ("epochs", "batch_size", "curriculum_k", "eval_every"):
            if getattr(self, name) < 1:
                problems.append(f"{name} {getattr(self, name)} (must be >= 1)")
        if not 0.0 <= self.dropout < 1.0:
            problems.append(f"dropout {self.dropout} (must be in [0, 1))")
        if self.lr <= 0:
            problems.append(f"lr {self.lr} (must be > 0)")
        if self.weight_decay < 0 or self.momentum < 0 or self.grad_clip < 0:
            problems.append("weight_decay, momentum and grad_clip must be >= 0")
        if problems:
            raise ValueError("ActionLSTMConfig: bad " + "; bad ".join(problems))

    @classmethod
    def paper(cls, **overrides: Any) -> ActionLSTMConfig:
        """The paper's model and schedule (§V, §VI-A)."""
        base: dict[str, Any] = dict(
            variant="paper",
            hidden=512,
            feature_hidden=256,
            epochs=300,
            batch_size=40,
            optimizer="sgd",
            lr=0.1,
            momentum=0.9,
            weight_decay=5e-4,
            curriculum_k=100,
            select_decoder="greedy",
            dropout=0.0,
        )
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ActionLSTMConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"ActionLSTMConfig: unknown fields {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        return cls(**data)


def factored_scores(action_logits: torch.Tensor, object_logits: torch.Tensor) -> torch.Tensor:
    """(batch, A*O + 1) log-scores of the decoders: log p(a) + log p(o) for every pair (eq. 4's
    independence), the stop column log p(stop) + log p(stop)."""
    action_lp = F.log_softmax(action_logits, dim=-1)  # (batch, A + 1)
    object_lp = F.log_softmax(object_logits, dim=-1)  # (batch, O + 1)
    pairs = action_lp[:, :-1, None] + object_lp[:, None, :-1]  # (batch, A, O)
    stop = action_lp[:, -1] + object_lp[:, -1]
    return torch.cat([pairs.flatten(1), stop[:, None]], dim=1)


class SceneTaskEncoder(nn.Module):
    """Eq. 5's first two lines: f^I and f^T to h0 (plus, for "ours", pooled object tokens)."""

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, pooled_dim: int = 0) -> None:
        super().__init__()
        self.image = nn.Linear(spec.image_dim, config.feature_hidden)
        self.task = nn.Linear(spec.task_dim, config.feature_hidden)
        self.h0 = nn.Linear(2 * config.feature_hidden + pooled_dim, config.hidden)

    def forward(
        self, features: dict[str, torch.Tensor], pooled: torch.Tensor | None = None
    ) -> torch.Tensor:
        f_it = [F.relu(self.image(features["image"])), F.relu(self.task(features["task"]))]
        if pooled is not None:
            f_it.append(pooled)
        return self.h0(torch.cat(f_it, dim=-1))  # (batch, hidden)


class ActionLSTM(nn.Module):
    """Two heads (primitive action, object), each with a stop class, over an LSTM of `hidden`."""

    kind = "action_lstm"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        super().__init__()
        self.config, self.spec = config, spec
        self.n_in_actions = spec.n_actions + 1  # + start
        self.n_in_objects = spec.n_objects + 1
        self.ours = config.variant == "ours"
        if self.ours and spec.object_dim <= 0:
            raise ValueError("variant 'ours' needs object tokens: spec.object_dim is 0")
        self.objects = ObjectTokens(config, spec) if self.ours else None
        self.encoder = SceneTaskEncoder(config, spec, 2 * config.object_hidden if self.ours else 0)
        # "ours" also feeds each step the previous object's distances to every token (the start
        # token's row is the agent's): where the plan just was, relative to everything else.
        n_in = self.n_in_actions + self.n_in_objects + (spec.n_slots if self.ours else 0)
        self.rnn = self._make_rnn(n_in, config.hidden)
        self.drop = nn.Dropout(config.dropout)
        self._make_heads(config.hidden)
        self.candidates = CandidateScorer(config, spec) if self.ours else None
        if self.ours:
            if domain is None:
                raise ValueError("variant 'ours' needs the domain (its task graphs)")
            self.feasibility = Feasibility(config, spec, domain)
            # How strongly the root's feasibility argues against task_fail (learned).
            self.fail_weight = nn.Parameter(torch.tensor([1.0, 0.0]))
            is_fail = [a == spec.action_tokens.index("task_fail") for a in candidate_ids(spec)[0]]
            self.register_buffer("fail_candidate", torch.tensor(is_fail), persistent=False)

    # -- the parts subclasses (baselines) replace ------------------------------------------

    def _make_rnn(self, n_in: int, hidden: int) -> nn.Module:
        return nn.LSTM(n_in, hidden, batch_first=True)

    def _initial_state(self, h0: torch.Tensor) -> Any:
        return (h0[None].contiguous(), torch.zeros_like(h0)[None])  # c0 = 0

    def _make_heads(self, head_in: int) -> None:
        self.action_head = nn.Linear(head_in, self.spec.n_actions + 1)  # + stop
        self.object_head = nn.Linear(head_in, self.spec.n_objects + 1)

    def _logits(self, out: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return self.action_head(out), self.object_head(out)

    def _loss(
        self, logits: tuple[torch.Tensor, ...], targets: dict[str, torch.Tensor]
    ) -> torch.Tensor:
        action_logits, object_logits = logits[:2]
        loss_a = F.cross_entropy(
            action_logits.flatten(0, 1), targets["action"].flatten(), ignore_index=IGNORE
        )
        loss_o = F.cross_entropy(
            object_logits.flatten(0, 1), targets["object"].flatten(), ignore_index=IGNORE
        )
        return loss_a + loss_o

    def _scores(self, logits: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return factored_scores(logits[0], logits[1])

    # -- shared ---------------------------------------------------------------------------

    def _context(self, features: dict[str, torch.Tensor]) -> dict[str, Any]:
        """h0 and, for "ours", what the inputs and the candidate scorer read per sample."""
        if not self.ours:
            return {"h0": self.encoder(features)}
        tokens, pooled = self.objects(features)
        return {
            "h0": self.encoder(features, pooled),
            "distances": features["distances"],
            "rows": features["rows"],
            "prepared": self.candidates.prepare(tokens, features),
            "feasible": self.feasibility(features),  # (batch,) log-odds
        }

    def _inputs(
        self, prev_action: torch.Tensor, prev_object: torch.Tensor, context: dict[str, Any]
    ) -> torch.Tensor:
        parts = [
            F.one_hot(prev_action, self.n_in_actions).float(),
            F.one_hot(prev_object, self.n_in_objects).float(),
        ]
        if self.ours:
            distances = context["distances"]  # (batch, K, K); row n_objects = the agent
            index = prev_object[..., None].expand(*prev_object.shape, distances.shape[2])
            parts.append(distances.gather(1, index))
        return torch.cat(parts, dim=-1)  # (batch, steps, n_in)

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
        """Teacher forcing: `batch` holds the features and prev_action/prev_object (batch, T)
        (start token first), for "ours" also `allowed` (batch, T, J) from the automaton;
        `targets` action/object/atomic (batch, T), IGNORE where padded."""
        context = self._context(batch)
        h0 = self.drop(context["h0"])
        prev_a, prev_o = batch["prev_action"], batch["prev_object"]
        x = self._inputs(prev_a, prev_o, context)  # (batch, T, n_in)
        out, _ = self.rnn(x, self._initial_state(h0))  # (batch, T, hidden)
        out = self.drop(out)
        logits = self._logits(out)
        if self.ours:
            last, has = track_plan(prev_a, prev_o, self.spec.n_actions, self.spec.n_objects)
            known = "context_object" in batch and "allowed" in batch
            graph_context, allowed = self._graph(batch if known else None, tuple(prev_a.shape))
            joint = self._candidate_logits(
                context, out, logits, last, has, prev_o, graph_context, allowed
            )
            logits = (*logits, joint)
        if targets is None:
            return logits, None
        loss = self._loss(logits, targets)
        if self.ours:
            allowed = batch.get("allowed")
            joint = logits[-1] if allowed is None else logits[-1].masked_fill(~allowed, NEG)
            loss = loss + F.cross_entropy(
                joint.flatten(0, 1), targets["atomic"].flatten(), ignore_index=IGNORE
            )
        return logits, loss

    # -- the decoders' step interface (ml.decode) ------------------------------------------

    def begin(self, features: dict[str, torch.Tensor]) -> Any:
        context = self._context(features)
        batch = context["h0"].shape[0]
        tracked = None
        if self.ours:
            n_a = self.spec.n_actions
            last = torch.full((batch, n_a + 1), self.spec.n_objects, dtype=torch.long)
            tracked = (last, torch.zeros(batch, n_a + 1))
        return (self._initial_state(context["h0"]), context, tracked)

    def step(
        self,
        state: Any,
        prev_action: torch.Tensor,
        prev_object: torch.Tensor,
        graph: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, Any]:
        rnn_state, context, tracked = state
        x = self._inputs(prev_action[:, None], prev_object[:, None], context)  # (batch, 1, n_in)
        out, rnn_state = self.rnn(x, rnn_state)  # (batch, 1, hidden)
        logits = self._logits(out)
        if not self.ours:
            return self._scores(tuple(t[:, 0] for t in logits)), (rnn_state, context, None)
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
