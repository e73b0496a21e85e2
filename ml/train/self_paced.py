"""Which or-node decisions teach, paced by their own loss: self-paced learning (Kumar et
al., 2010, hard weights) and a soft down-weighting of the hard ones (the generalised
cross-entropy of Zhang and Sabuncu, 2018).

    from ml.train.self_paced import paced_nll, threshold_at
    loss, admitted = paced_nll(logits, targets, "sample", threshold_at(training, epoch), q)

Self-paced: a decision enters eq. 2 only while its loss is below a threshold that grows each
epoch (`self_paced` in the first, times `self_paced_growth` per epoch after it), so what the
input answers for many samples can be fitted before the decisions that only a sample's
identity explains; growth 1 keeps it fixed, a cap on a decision's loss. Soft (`hard_down` =
q > 0): each decision's eq. 2 term is weighted by p(target)^q, detached: the gradient of
(1 - p^q) / q, which a decision the model contradicts moves little. Nothing here knows a
domain: it sees losses only.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ml.encode.plans import IGNORE
from ml.models.config import AOGLSTMTraining


def threshold_at(training: AOGLSTMTraining, epoch: int) -> float | None:
    """The loss below which a decision is admitted in `epoch` (1-based); None when every
    decision is (self-paced learning off)."""
    if training.self_paced <= 0:
        return None
    return training.self_paced * training.self_paced_growth ** (epoch - 1)


def paced_nll(
    logits: torch.Tensor,
    targets: torch.Tensor,
    per: str,
    threshold: float | None = None,
    q: float = 0.0,
) -> tuple[torch.Tensor, int]:
    """Eq. 2 for logits (B, T, n_b) and targets (B, T) at the scale `per` (as branch_nll:
    "sample" sums each sample's or-nodes and averages over samples, "or_node" averages over
    the or-nodes), with a decision whose loss is at or above `threshold` given no gradient
    and each other one weighted by p(target)^q. Also returns how many decisions it admitted."""
    nll = F.cross_entropy(
        logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE, reduction="none"
    ).view_as(targets)  # (B, T); 0 where IGNORE
    real = targets != IGNORE
    with torch.no_grad():
        weight = real.float()
        if threshold is not None:
            weight = weight * (nll < threshold).float()
        if q > 0:
            weight = weight * torch.exp(-q * nll)  # p(target)^q
    total = (weight * nll).sum()
    scale = targets.shape[0] if per == "sample" else int(real.sum())
    return total / max(scale, 1), int((weight > 0).sum())
