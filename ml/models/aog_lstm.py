"""The AOG-LSTM of the paper (eq. 1): a branch at every or-node of a task's AOG, in parse order.

    f_IT = [relu(W_fI f^I), relu(W_fT f^T)];  c0 = 0;  h0 = W_hf f_IT
    [h_t, c_t] = LSTM(W_AOG f^AOG_t, h_{t-1}, c_{t-1})
    p_t = softmax(W_hp h_t + b_p), masked to the branches the t-th or-node has

f^AOG_t is the paper's encoding of the graph pruned by the choices before step t (the
annotated ones in training, the predicted ones at inference; ml.encode.aog). Loss eq. 2: the
negative log-likelihood of the chosen branches, averaged over the or-nodes of the batch, or
(training loss_per="sample", the paper's scale) summed over each sample's or-nodes and averaged
over the samples.

Batches come from `ml.encode.parses.encode_batch`; `forward` is teacher forcing,
`begin`/`step` decode one or-node at a time (ml.generate). Our AOG-LSTM, which scores each
branch from what the decision is about, is ml.models.aog_lstm_ours; it reuses this file's
LSTM and replaces the head.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.domain import Domain
from ml.encode.parse_states import ParseStates
from ml.encode.parses import AOGBatch, DomainCodec
from ml.encode.plans import IGNORE
from ml.encode.scenes import task_one_hot
from ml.models.config import AOGLSTMConfig

NEG_INF = -1e9  # logit of a branch the or-node does not have


def branch_nll(logits: torch.Tensor, targets: torch.Tensor, per: str = "or_node") -> torch.Tensor:
    """Eq. 2 for logits (B, T, n_b) and targets (B, T): the mean over the or-nodes, or
    (per="sample") the sum over each sample's or-nodes, averaged over the samples."""
    if per == "sample":
        total = F.cross_entropy(
            logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE, reduction="sum"
        )
        return total / max(targets.shape[0], 1)
    return F.cross_entropy(logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE)


class ImageTaskEncoder(nn.Module):
    """h0 = W_hf [relu(W_fI f^I), relu(W_fT f^T)] (eq. 1)."""

    def __init__(self, image_dim: int, n_tasks: int, config: AOGLSTMConfig) -> None:
        super().__init__()
        self.image = nn.Linear(image_dim, config.architecture.feature_hidden)
        self.task = nn.Linear(n_tasks, config.architecture.feature_hidden)
        self.h0 = nn.Linear(2 * config.architecture.feature_hidden, config.architecture.hidden)
        self.dropout = nn.Dropout(config.architecture.dropout)
        self.noise = config.training.image_noise

    def forward(self, image: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        if self.training and self.noise > 0:
            # Gaussian noise on f^I while training: no exact coordinate to memorise a scene by;
            # the 0/1 attribute bits stay readable.
            image = image + self.noise * torch.randn_like(image)
        f_it = torch.cat([F.relu(self.image(image)), F.relu(self.task(task))], dim=-1)
        return self.h0(self.dropout(f_it))  # (B, hidden)


class AOGLSTM(nn.Module):
    """Eq. 1: an LSTM over the pruned graph's encodings; a softmax over branches per or-node."""

    kind = "aog_lstm"

    def __init__(
        self, config: AOGLSTMConfig, domain: Domain, codec: DomainCodec | None = None
    ) -> None:
        super().__init__()
        self.config = config
        self.codec = codec or DomainCodec(domain)
        self.domain = domain
        self.tables = self.codec.tables
        self.n_tasks = domain.n_tasks
        self.max_branches = self.tables.max_branches
        tables = self.tables.tensors()
        for name, value in tables.items():
            self.register_buffer(name, value, persistent=False)
        self.table_names = tuple(tables)  # the graph tables' buffers, by name
        self.dropout = nn.Dropout(config.architecture.dropout)
        if self.uses_lstm:
            self.encoder = ImageTaskEncoder(self.codec.scenes.image_dim, domain.n_tasks, config)
            self.aog_input = nn.Linear(
                self.codec.states.encoder.dim, config.architecture.feature_hidden
            )
            self.lstm = nn.LSTM(
                config.architecture.feature_hidden, config.architecture.hidden, batch_first=True
            )
        self._make_scorer(config, domain)

    def _make_scorer(self, config: AOGLSTMConfig, domain: Domain) -> None:
        self.head = nn.Linear(config.architecture.hidden, self.max_branches)  # W_hp, b_p

    @property
    def uses_lstm(self) -> bool:
        return True

    @property
    def states(self) -> ParseStates:
        return self.codec.states

    # -- the parts shared by teacher forcing and decoding ---------------------------------

    def begin(self, batch: AOGBatch) -> dict[str, Any]:
        """Per-sample context computed once: h0 and c0."""
        ctx: dict[str, Any] = {"rows": batch.rows, "scenes": batch.scenes}
        if self.uses_lstm:
            task = task_one_hot(self.task_number[batch.rows], self.n_tasks)
            h0 = self.encoder(batch.scenes.image, task)  # (B, hidden)
            ctx["hc"] = (h0.unsqueeze(0), torch.zeros_like(h0).unsqueeze(0))
        return ctx

    def _valid(self, states: torch.Tensor) -> torch.Tensor:
        """(B, T, n_b): which branch slots the or-nodes of states (B, T) have."""
        n_branches = self.states.tensors()["n_branches"][states]  # (B, T)
        return torch.arange(self.max_branches) < n_branches.unsqueeze(-1)

    def _scores(
        self, ctx: dict[str, Any], states: torch.Tensor, h: torch.Tensor | None
    ) -> torch.Tensor:
        """Branch logits (B, T, n_b) for states (B, T) and LSTM outputs h (B, T, hidden)."""
        logits = self.head(self.dropout(h))  # (B, T, n_b)
        return logits.masked_fill(~self._valid(states), NEG_INF)

    def l1_penalty(self) -> torch.Tensor:
        """The sparsity penalty of ours' linear scores: none for the paper's model."""
        return torch.zeros(())

    def penalty(self) -> torch.Tensor:
        """What the trainer adds to the loss: the L1 penalty, plus config.image_decay times
        the squared weights of the scene path W_fI. With 215 annotations, f^I's coordinates
        let the model tell every training scene apart; the decay makes that costly, so the
        scene path keeps the few inputs that decide many samples (the cup's content)."""
        penalty = self.l1_penalty()
        decay = self.config.training.image_decay
        if self.uses_lstm and decay > 0:
            penalty = penalty + decay * self.encoder.image.weight.square().sum()
        return penalty

    # -- teacher forcing ------------------------------------------------------------------

    def forward(
        self, batch: AOGBatch, targets: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Teacher forcing over the annotated states: logits (B, T, n_b) and loss eq. 2."""
        ctx = self.begin(batch)
        h = None
        if self.uses_lstm:
            # Project each distinct state's AOG encoding once (few distinct prefixes a batch).
            unique, inverse = torch.unique(batch.states, return_inverse=True)
            x = self.aog_input(self.states.tensors()["aog"][unique])[inverse]
            h, _ = self.lstm(self.dropout(x), ctx["hc"])  # (B, T, hidden)
        logits = self._scores(ctx, batch.states, h)
        loss = None
        if targets is not None:
            loss = branch_nll(logits, targets, self.config.training.loss_per)
        return logits, loss

    # -- decoding, one or-node at a time ---------------------------------------------------

    def step(self, ctx: dict[str, Any], states: torch.Tensor) -> torch.Tensor:
        """Logits (B, n_b) at the or-nodes of states (B,); advances ctx's LSTM state."""
        h = None
        if self.uses_lstm:
            if "aog" not in ctx:  # every state's projected encoding, once per decoded batch
                ctx["aog"] = self.aog_input(self.states.tensors()["aog"])  # (n_states, f)
            x = ctx["aog"][states].unsqueeze(1)  # (B, 1, feature_hidden)
            h, ctx["hc"] = self.lstm(x, ctx["hc"])
        return self._scores(ctx, states.unsqueeze(1), h).squeeze(1)
