"""An ensemble of AOG-LSTMs, and the builder of either AOG-LSTM (one model or an ensemble).

    model = build_aog_lstm(AOGLSTMOurs, AOGLSTMConfig(ensemble=3), domain, seed=0)

Callers build through the registry: `ml.models.build_model("aog_lstm_ours", config, domain)`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.domain import Domain
from ml.encode.parse_states import ParseStates
from ml.encode.parses import AOGBatch, DomainCodec
from ml.encode.plans import IGNORE
from ml.models.aog_lstm import AOGLSTM
from ml.models.config import AOGLSTMConfig


class AOGLSTMEnsemble(nn.Module):
    """Members trained with different seeds; the or-node distribution is their average.

    Averaging the members' probabilities also calibrates the uncertainty: where members
    disagree, the averaged distribution is flatter, and its entropy higher.
    """

    def __init__(self, members: Sequence[AOGLSTM]) -> None:
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
        self.kind = members[0].kind  # the members' kind: a checkpoint rebuilds them
        self.members = nn.ModuleList(members)
        self.config = members[0].config
        self.domain = members[0].domain
        self.codec = members[0].codec

    @property
    def states(self) -> ParseStates:
        return self.codec.states

    def forward(
        self, batch: AOGBatch, targets: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """log of the averaged probabilities (B, T, n_b), and its NLL over the targets."""
        probs = torch.stack([m(batch)[0].softmax(-1) for m in self.members]).mean(0)
        logits = probs.clamp(min=1e-12).log()
        loss = None
        if targets is not None:
            loss = F.nll_loss(logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE)
        return logits, loss

    def begin(self, batch: AOGBatch) -> list[dict[str, Any]]:
        return [m.begin(batch) for m in self.members]

    def step(self, ctx: list[dict[str, Any]], states: torch.Tensor) -> torch.Tensor:
        members = zip(self.members, ctx, strict=True)
        probs = torch.stack([m.step(c, states).softmax(-1) for m, c in members])
        return probs.mean(0).clamp(min=1e-12).log()  # (B, n_b)


def build_aog_lstm(
    model_class: type[AOGLSTM], config: AOGLSTMConfig, domain: Domain, seed: int = 0
) -> AOGLSTM | AOGLSTMEnsemble:
    """A freshly initialised model of `model_class` (an ensemble when ensemble > 1),
    member k seeded with seed + k."""
    codec = DomainCodec(domain)
    members = []
    for k in range(config.architecture.ensemble):
        torch.manual_seed(seed + k)
        members.append(model_class(config, domain, codec))
    return members[0] if config.architecture.ensemble == 1 else AOGLSTMEnsemble(members)
