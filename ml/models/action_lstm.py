"""The Action-LSTM of the paper (eq. 5): a task's atomic-action sequence from scene and task.

    f_IT = [relu(W_fI f^I), relu(W_fT f^T)];  h0 = W_hf f_IT (512-d);  c0 = 0
    [h_t, c_t] = LSTM(f^A_t, h_{t-1}, c_{t-1});  f^A_t = one-hot(a_{t-1}) ++ one-hot(o_{t-1})
    p(a_t) = softmax(W_ah h_t + b_a);  p(o_t) = softmax(W_oh h_t + b_o)

The first input is the start token, the last target the stop token (one extra class on each
head). Loss eq. 6-7: the negative log-likelihood of action and object at every step, averaged
over the steps of the batch (eq. 6 sums; the mean only rescales the learning rate).

`forward(batch, targets)` is teacher forcing and returns ((action_logits, object_logits),
loss); the decoders (ml.decode) use `begin`/`step`. The baselines (ml.models.rnn, .joint)
replace the recurrent unit or the heads; our Action-LSTM (ml.models.action_lstm_ours) keeps
this backbone and adds to it.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.plans import IGNORE, ModelSpec
from ml.models.config import ActionLSTMConfig


def factored_scores(action_logits: torch.Tensor, object_logits: torch.Tensor) -> torch.Tensor:
    """(batch, A*O + 1) log-scores of the decoders: log p(a) + log p(o) for every pair (eq. 4's
    independence), the stop column log p(stop) + log p(stop)."""
    action_lp = F.log_softmax(action_logits, dim=-1)  # (batch, A + 1)
    object_lp = F.log_softmax(object_logits, dim=-1)  # (batch, O + 1)
    pairs = action_lp[:, :-1, None] + object_lp[:, None, :-1]  # (batch, A, O)
    stop = action_lp[:, -1] + object_lp[:, -1]
    return torch.cat([pairs.flatten(1), stop[:, None]], dim=1)


class SceneTaskEncoder(nn.Module):
    """Eq. 5's first two lines: f^I and f^T to h0 (plus, for ours, pooled object tokens)."""

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, pooled_dim: int = 0) -> None:
        super().__init__()
        self.image = nn.Linear(spec.image_dim, config.architecture.feature_hidden)
        self.task = nn.Linear(spec.task_dim, config.architecture.feature_hidden)
        self.h0 = nn.Linear(
            2 * config.architecture.feature_hidden + pooled_dim, config.architecture.hidden
        )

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
        self._build(config, spec, domain)

    def _build(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any) -> None:
        """The layers, in the order their weights are drawn from the seed."""
        self.encoder = SceneTaskEncoder(config, spec)
        self.rnn = self._make_rnn(self.n_in_actions + self.n_in_objects, config.architecture.hidden)
        self.drop = nn.Dropout(config.architecture.dropout)
        self._make_heads(config.architecture.hidden)

    # -- the parts the baselines replace ---------------------------------------------------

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

    # -- inputs ------------------------------------------------------------------------------

    def _context(self, features: dict[str, torch.Tensor]) -> dict[str, Any]:
        """What every step reads of a sample: h0."""
        return {"h0": self.encoder(features)}

    def _inputs(
        self, prev_action: torch.Tensor, prev_object: torch.Tensor, context: dict[str, Any]
    ) -> torch.Tensor:
        parts = [
            F.one_hot(prev_action, self.n_in_actions).float(),
            F.one_hot(prev_object, self.n_in_objects).float(),
        ]
        return torch.cat(parts, dim=-1)  # (batch, steps, n_in)

    # -- teacher forcing -------------------------------------------------------------------

    def _teacher_forced(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, Any], Any]:
        """The context and the LSTM outputs (batch, T, hidden) over the annotated prefixes."""
        context = self._context(batch)
        h0 = self.drop(context["h0"])
        x = self._inputs(batch["prev_action"], batch["prev_object"], context)  # (batch, T, n_in)
        out, _ = self.rnn(x, self._initial_state(h0))  # (batch, T, hidden)
        return context, self.drop(out)

    def forward(
        self, batch: dict[str, torch.Tensor], targets: dict[str, torch.Tensor] | None = None
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
        """Teacher forcing: `batch` holds the features and prev_action/prev_object (batch, T)
        (start token first); `targets` action/object/atomic (batch, T), IGNORE where padded.
        Returns ((action_logits (batch, T, A + 1), object_logits (batch, T, O + 1)), loss)."""
        _, out = self._teacher_forced(batch)
        logits = self._logits(out)
        return logits, None if targets is None else self._loss(logits, targets)

    # -- the decoders' step interface (ml.decode) ------------------------------------------

    def begin(self, features: dict[str, torch.Tensor]) -> Any:
        context = self._context(features)
        return (self._initial_state(context["h0"]), context)

    def _advance(
        self, rnn_state: Any, prev_action: torch.Tensor, prev_object: torch.Tensor, context: Any
    ) -> tuple[torch.Tensor, Any]:
        """One LSTM step: outputs (batch, 1, hidden) and the new state."""
        x = self._inputs(prev_action[:, None], prev_object[:, None], context)  # (batch, 1, n_in)
        return self.rnn(x, rnn_state)

    def step(
        self,
        state: Any,
        prev_action: torch.Tensor,
        prev_object: torch.Tensor,
        graph: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, Any]:
        rnn_state, context = state
        out, rnn_state = self._advance(rnn_state, prev_action, prev_object, context)
        logits = self._logits(out)
        return self._scores(tuple(t[:, 0] for t in logits)), (rnn_state, context)
