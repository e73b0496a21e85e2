"""The paper's nearest-neighbour baseline (§VI-C).

The training sample of the same task whose image features f^I are nearest (Euclidean) to the
query's; its annotated plan is the answer (any task's nearest sample when the task has none,
as for the unseen tasks). It answers whole plans (`predict`), not steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from torch import nn

from ml.domain.aog import AtomicAction
from ml.encode.plans import ModelSpec
from ml.models.config import ActionLSTMConfig


class NearestNeighbour(nn.Module):
    """The plan of the nearest training sample (same task) in f^I space."""

    kind = "nn"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, domain: Any = None) -> None:
        super().__init__()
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
