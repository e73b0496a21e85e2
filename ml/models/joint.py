"""The paper's independence ablation (§VI-E): the Action-LSTM with one softmax over the atomic
actions instead of two heads.

The softmax is over every AOG leaf (the paper's 35-way softmax; 38 leaves in the household
domain) + stop; an atomic action outside the AOGs is never predicted.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from ml.encode.plans import IGNORE
from ml.models.action_lstm import ActionLSTM
from ml.models.relational import NEG, candidate_ids


class JointActionLSTM(ActionLSTM):
    """One softmax over the atomic actions the AOGs contain (+ stop), not two heads."""

    kind = "joint"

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
