"""The curriculum of the paper's eq. 6: which training samples count at a given epoch.

Annotated samples (uncertainty None) always count. A generated sample counts only while its
uncertainty H (mean or-node entropy, nats) is below the threshold tau; tau starts at
`tau_start` (the paper: 0.2) and grows by `tau_step` (0.2) every `k_epochs` epochs (the paper:
K = 100), so training starts on the most reliable generated samples and takes in harder ones
later. With `enabled=False` every sample counts from the first epoch ("w/o CL").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Curriculum:
    tau_start: float = 0.2
    tau_step: float = 0.2
    k_epochs: int = 100
    enabled: bool = True

    def __post_init__(self) -> None:
        if self.k_epochs < 1:
            raise ValueError(f"curriculum k_epochs must be >= 1, got {self.k_epochs}")
        if self.tau_step < 0:
            raise ValueError(f"curriculum tau_step must be >= 0, got {self.tau_step}")
        if not math.isfinite(self.tau_start):
            raise ValueError(f"curriculum tau_start must be finite, got {self.tau_start}")

    def threshold(self, epoch: int) -> float:
        """tau at a 0-based epoch; +inf when the curriculum is off."""
        if not self.enabled:
            return math.inf
        return self.tau_start + self.tau_step * (epoch // self.k_epochs)

    def included(self, uncertainties: Sequence[float | None], epoch: int) -> np.ndarray:
        """Boolean mask (n,) of the samples in the curriculum at `epoch` (eq. 6's indicator)."""
        tau = self.threshold(epoch)
        return np.array([u is None or u < tau for u in uncertainties], dtype=bool)
