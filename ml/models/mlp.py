"""The paper's MLP baseline (§VI-C): no recurrence.

    [f^I, f^T, the previous t-1 atomic actions (one-hots in fixed slots)] -> FC 512 + ReLU
    -> the two heads (action, object); repeated until stop.

It speaks the decoders' begin/step interface (ml.decode).
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.plans import IGNORE, ModelSpec
from ml.models.action_lstm import factored_scores
from ml.models.config import ActionLSTMConfig


class MLPBaseline(nn.Module):
    """Two FC layers over task, image and the plan so far; no recurrence."""

    kind = "mlp"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        super().__init__()
        self.config, self.spec = config, spec
        self.slots = max(spec.max_plan_len, 1)
        self.token_dim = (spec.n_actions + 1) + (spec.n_objects + 1)
        n_in = spec.image_dim + spec.task_dim + self.slots * self.token_dim
        self.hidden = nn.Linear(n_in, config.architecture.hidden)
        self.drop = nn.Dropout(config.architecture.dropout)
        self.action_head = nn.Linear(config.architecture.hidden, spec.n_actions + 1)
        self.object_head = nn.Linear(config.architecture.hidden, spec.n_objects + 1)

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
