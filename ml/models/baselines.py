"""The paper's baselines (§VI-C) and its independence ablation (§VI-E), same inputs as ours.

- NN: the training sample of the same task whose image features f^I are nearest (Euclidean)
  to the query's; its annotated plan is the answer (any task's nearest sample when the task
  has none, as for the unseen tasks).
- MLP: [f^I, f^T, the previous t-1 atomic actions (one-hots in fixed slots)] -> FC 512 + ReLU
  -> the two heads (action, object); repeated until stop.
- RNN: the Action-LSTM with a plain tanh recurrent unit of 512 instead of the LSTM cell
  (either variant).
- joint: the Action-LSTM with one softmax over the atomic actions (every AOG leaf, the
  paper's 35-way softmax; 38 leaves in the household domain) + stop instead of two heads.

MLP, NN and joint are built in the paper's variant only (they are the paper's comparisons).

The sequence baselines speak the decoders' begin/step interface (ml.decode); NN answers whole
plans (`predict`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.aog import AtomicAction
from ml.encode.plans import IGNORE, ModelSpec
from ml.models.action_lstm import ActionLSTM, ActionLSTMConfig, factored_scores
from ml.models.relational import NEG, candidate_ids


def _paper_only(kind: str, config: ActionLSTMConfig) -> None:
    if config.variant != "paper":
        raise ValueError(
            f"the {kind} baseline exists in the paper's variant only, got variant "
            f"{config.variant!r}; use variant='paper'"
        )


class RNNBaseline(ActionLSTM):
    """Eq. 5 with h_t = tanh(W x_t + U h_{t-1} + b): no memory cell."""

    kind = "rnn"

    def _make_rnn(self, n_in: int, hidden: int) -> nn.Module:
        return nn.RNN(n_in, hidden, nonlinearity="tanh", batch_first=True)

    def _initial_state(self, h0: torch.Tensor) -> Any:
        return h0[None].contiguous()


class JointActionLSTM(ActionLSTM):
    """One softmax over the atomic actions the AOGs contain (+ stop), not two heads."""

    kind = "joint"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        _paper_only(self.kind, config)
        super().__init__(config, spec)

    def _make_heads(self, head_in: int) -> None:
        spec = self.spec
        self.atomic_head = nn.Linear(head_in, len(spec.atomic_actions) + 1)  # + stop
        ids = candidate_ids(spec)[2]  # the AOGs' atomic actions, then stop
        self.register_buffer("table_ids", torch.tensor(ids, dtype=torch.long), persistent=False)

    def _logits(self, out: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (self.atomic_head(out),)

    def _loss(
        self, logits: tuple[torch.Tensor, ...], targets: dict[str, torch.Tensor]
    ) -> torch.Tensor:
        return F.cross_entropy(
            logits[0].flatten(0, 1), targets["atomic"].flatten(), ignore_index=IGNORE
        )

    def _scores(self, logits: tuple[torch.Tensor, ...]) -> torch.Tensor:
        lp = F.log_softmax(logits[0], dim=-1)  # (batch, atomic + 1)
        table = lp.new_full((lp.shape[0], self.spec.index.stop + 1), NEG)
        return table.index_copy(1, self.table_ids, lp)  # atomic actions outside the AOGs: never


class MLPBaseline(nn.Module):
    """Two FC layers over task, image and the plan so far; no recurrence."""

    kind = "mlp"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        super().__init__()
        _paper_only(self.kind, config)
        self.config, self.spec = config, spec
        self.slots = max(spec.max_plan_len, 1)
        self.token_dim = (spec.n_actions + 1) + (spec.n_objects + 1)
        n_in = spec.image_dim + spec.task_dim + self.slots * self.token_dim
        self.hidden = nn.Linear(n_in, config.hidden)
        self.drop = nn.Dropout(config.dropout)
        self.action_head = nn.Linear(config.hidden, spec.n_actions + 1)
        self.object_head = nn.Linear(config.hidden, spec.n_objects + 1)

    def _tokens(self, prev_action: torch.Tensor, prev_object: torch.Tensor) -> torch.Tensor:
        return torch.cat(
            [
                F.one_hot(prev_action, self.spec.n_actions + 1).float(),
                F.one_hot(prev_object, self.spec.n_objects + 1).float(),
            ],
            dim=-1,
        )

    def _heads(self, base: torch.Tensor, history: torch.Tensor) -> tuple[torch.Tensor, ...]:
        hidden = self.drop(F.relu(self.hidden(torch.cat([base, history], dim=-1))))
        return self.action_head(hidden), self.object_head(hidden)

    def forward(
        self, batch: dict[str, torch.Tensor], targets: dict[str, torch.Tensor] | None = None
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
        prev_a, prev_o = batch["prev_action"], batch["prev_object"]  # (batch, steps)
        n, steps = prev_a.shape
        base = torch.cat([batch["image"], batch["task"]], dim=-1)  # (batch, in)
        # history[b, t, s] = the s-th atomic action of the plan when predicting step t (s < t).
        real = self._tokens(prev_a[:, 1:], prev_o[:, 1:])[:, : self.slots]  # (batch, L', tok)
        tok = real.new_zeros(n, self.slots, self.token_dim)
        tok[:, : real.shape[1]] = real
        seen = torch.arange(self.slots)[None, :] < torch.arange(steps)[:, None]  # (steps, L)
        history = (tok[:, None] * seen[None, :, :, None]).flatten(2)  # (batch, steps, L*tok)
        base = base[:, None].expand(n, steps, base.shape[-1])
        logits = self._heads(base, history)
        loss = None
        if targets is not None:
            loss = F.cross_entropy(
                logits[0].flatten(0, 1), targets["action"].flatten(), ignore_index=IGNORE
            ) + F.cross_entropy(
                logits[1].flatten(0, 1), targets["object"].flatten(), ignore_index=IGNORE
            )
        return logits, loss

    def begin(self, features: dict[str, torch.Tensor]) -> Any:
        base = torch.cat([features["image"], features["task"]], dim=-1)
        return (base, base.new_zeros(base.shape[0], self.slots, self.token_dim), 0)

    def step(
        self,
        state: Any,
        prev_action: torch.Tensor,
        prev_object: torch.Tensor,
        graph: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, Any]:
        base, history, t = state
        if 0 < t <= self.slots:  # step 0's input is the start token: nothing to remember yet
            history = history.clone()
            history[:, t - 1] = self._tokens(prev_action, prev_object)
        logits = self._heads(base, history.flatten(1))
        return factored_scores(*logits), (base, history, t + 1)


class NearestNeighbour(nn.Module):
    """The plan of the nearest training sample (same task) in f^I space."""

    kind = "nn"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        super().__init__()
        _paper_only(self.kind, config)
        self.config, self.spec = config, spec
        self.register_buffer("train_images", torch.zeros(0, spec.image_dim))
        self.register_buffer("train_tasks", torch.zeros(0, dtype=torch.long))
        self.plans: list[list[str]] = []

    def fit(
        self, images: torch.Tensor, tasks: torch.Tensor, plans: Sequence[Sequence[Any]]
    ) -> None:
        self.train_images = images.detach().clone().float()
        self.train_tasks = tasks.detach().clone().long()
        self.plans = [[str(a) for a in plan] for plan in plans]

    def get_extra_state(self) -> Any:
        return {"plans": self.plans}

    def set_extra_state(self, state: Any) -> None:
        self.plans = [list(p) for p in state["plans"]]

    @torch.no_grad()
    def predict(self, features: dict[str, torch.Tensor]) -> list[list[AtomicAction]]:
        if not self.plans:
            raise ValueError("the NN baseline has no training samples: call fit() first")
        queries = features["image"]  # (batch, image_dim)
        task_ids = features["task"].argmax(dim=1)  # (batch,)
        dist = torch.cdist(queries, self.train_images)  # (batch, train)
        same = task_ids[:, None] == self.train_tasks[None, :]  # (batch, train)
        # A task without training samples (an unseen task) falls back to every sample.
        same = same | ~same.any(dim=1, keepdim=True)
        nearest = dist.masked_fill(~same, float("inf")).argmin(dim=1)
        return [[AtomicAction.parse(s) for s in self.plans[i]] for i in nearest.tolist()]
