"""The paper's RNN baseline (§VI-C): the Action-LSTM with a plain tanh recurrent unit.

    h_t = tanh(W x_t + U h_{t-1} + b)   (no memory cell), of the Action-LSTM's size

Both Action-LSTMs exist with it: "rnn" is the paper's (ml.models.action_lstm), "rnn_ours"
ours (ml.models.action_lstm_ours).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from ml.models.action_lstm import ActionLSTM
from ml.models.action_lstm_ours import ActionLSTMOurs


class TanhRecurrence:
    """The recurrent unit of the RNN baseline, for either Action-LSTM."""

    def _make_rnn(self, n_in: int, hidden: int) -> nn.Module:
        return nn.RNN(n_in, hidden, nonlinearity="tanh", batch_first=True)

    def _initial_state(self, h0: torch.Tensor) -> Any:
        return h0[None].contiguous()


class RNNBaseline(TanhRecurrence, ActionLSTM):
    """Eq. 5 with h_t = tanh(W x_t + U h_{t-1} + b): no memory cell."""

    kind = "rnn"


class RNNOurs(TanhRecurrence, ActionLSTMOurs):
    """Our Action-LSTM with the same tanh unit."""

    kind = "rnn_ours"
