"""The configs of the two model families: model size and training schedule, checked alike.

    AOGLSTMConfig()            # ours: what the service trains
    AOGLSTMConfig.paper()      # the paper's schedule (§V, §VI-A)
    ActionLSTMConfig.from_dict(checkpoint["config"])

Which architecture a config builds is the model kind (ml.models.KINDS: "aog_lstm" is the
paper's, "aog_lstm_ours" ours, ...); a config holds sizes and the schedule. Fields a kind does
not read (ours' scorer sizes for the paper's model) are ignored by it. Every config refuses
bad values when created, naming each bad field with the allowed values in one message.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any, Self

OPTIMIZERS = ("sgd", "adam")
LOSS_PER = ("or_node", "sample")  # eq. 2's negative log-likelihood, averaged over either
SELECT_ON = ("sequence", "or_node")


@dataclass(frozen=True)
class Config:
    """Base of the configs: checked on creation; plain-dict round trip for checkpoints."""

    def __post_init__(self) -> None:
        problems = self.problems()
        if problems:
            raise ValueError("; ".join(f"{type(self).__name__}.{p}" for p in problems))

    def problems(self) -> list[str]:
        """One "field=value: what it must be" per bad field."""
        return []

    def _check(
        self,
        problems: list[str],
        names: tuple[str, ...],
        *,
        integer: bool = False,
        minimum: float | None = None,
        above: float | None = None,
        below: float | None = None,
    ) -> None:
        for name in names:
            if any(p.startswith(f"{name}=") for p in problems):
                continue  # one problem per field
            value = getattr(self, name)
            if integer and (isinstance(value, bool) or not isinstance(value, int)):
                problems.append(f"{name}={value!r}: must be an integer")
            elif not isinstance(value, int | float) or isinstance(value, bool):
                problems.append(f"{name}={value!r}: must be a number")
            elif minimum is not None and not value >= minimum:
                problems.append(f"{name}={value!r}: must be >= {minimum}")
            elif above is not None and not value > above:
                problems.append(f"{name}={value!r}: must be > {above}")
            elif below is not None and not value < below:
                problems.append(f"{name}={value!r}: must be < {below}")

    def _choice(self, problems: list[str], name: str, allowed: tuple[str, ...]) -> None:
        value = getattr(self, name)
        if value not in allowed:
            problems.append(f"{name}={value!r}: allowed: {', '.join(allowed)}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Self:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"{cls.__name__}: unknown fields {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        return cls(**data)


@dataclass(frozen=True)
class AOGLSTMConfig(Config):
    """The AOG-LSTMs' size and training schedule. `AOGLSTMConfig.paper()` is the paper's."""

    hidden: int = 256  # LSTM size (the paper: 256)
    feature_hidden: int = 256  # each of relu(W_fI f^I), relu(W_fT f^T), and W_AOG f^AOG
    scorer_hidden: int = 0  # ours: > 0 adds an MLP of this width to the linear branch score
    lstm_in_scorer: bool = False  # ours: let h_t into the branch scores
    dropout: float = 0.1
    ensemble: int = 1  # members trained with seeds seed, seed + 1, ...; distributions averaged
    bootstrap: bool = False  # ensemble members train on bootstrap resamples (bagging)
    # training
    epochs: int = 150
    batch_size: int = 40
    optimizer: str = "adam"
    lr: float = 0.05  # ours is mostly linear scores that need large weights
    momentum: float = 0.9  # sgd only
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    l1: float = 3e-4  # ours: L1 penalty on the leaf feasibility weights (per pair)
    l1_scorer: float = 1e-3  # ours: L1 penalty on the branch scores' state weights
    # "or_node": the mean over the batch's or-nodes; "sample": eq. 2 as written, the sum over
    # each sample's or-nodes, then the mean over the batch's samples (the scale the paper's
    # SGD learning rate of 0.1 is set for: about 6x the gradient of the per-or-node mean here)
    loss_per: str = "or_node"
    val_every: int = 5  # epochs between model-selection checks on val
    # which val score picks the epoch first: the greedy parse's "sequence" accuracy, or the
    # teacher-forced "or_node" accuracy (the paper's "lowest validation error")
    select_on: str = "sequence"
    threads: int = 1  # torch intra-op threads while training (ml/train/context.py)

    def problems(self) -> list[str]:
        problems: list[str] = []
        self._choice(problems, "optimizer", OPTIMIZERS)
        self._choice(problems, "loss_per", LOSS_PER)
        self._choice(problems, "select_on", SELECT_ON)
        counts = ("hidden", "feature_hidden", "ensemble", "epochs", "batch_size", "val_every")
        self._check(problems, (*counts, "threads"), integer=True, minimum=1)
        self._check(problems, ("scorer_hidden",), integer=True, minimum=0)
        self._check(problems, ("lr", "grad_clip"), above=0)
        self._check(problems, ("weight_decay", "momentum", "l1", "l1_scorer"), minimum=0)
        self._check(problems, ("dropout",), minimum=0, below=1)
        return problems

    @classmethod
    def paper(cls, **overrides: Any) -> AOGLSTMConfig:
        """The paper's schedule: SGD, momentum 0.9, weight decay 5e-4, batch 40, lr 0.1, no
        dropout, one model; eq. 2 summed over each sample's or-nodes, and the epoch with the
        lowest validation or-node error.

        At the per-or-node mean, lr 0.1 moves this model too little: after 60 epochs its
        training loss was still 0.58 (train or-node accuracy 67%, gradient norms 0.1-0.2),
        so its outputs stayed near uniform. At eq. 2's per-sample sum it fits the
        annotations (100% by epoch ~110 of 150). docs/benchmark.md has the evidence."""
        base: dict[str, Any] = dict(
            dropout=0.0,
            optimizer="sgd",
            lr=0.1,
            weight_decay=5e-4,
            batch_size=40,
            ensemble=1,
            epochs=150,
            loss_per="sample",
            select_on="or_node",
        )
        return cls(**{**base, **overrides})


@dataclass(frozen=True)
class ActionLSTMConfig(Config):
    """The sequence models' size and training schedule. The defaults are our best
    configuration (what the service trains); `ActionLSTMConfig.paper()` is the paper's: eq. 5
    at 512, SGD with momentum 0.9, weight decay 5e-4, batch 40, lr 0.1, greedy decoding for
    selection.

    Ours is small on purpose: with 215 annotations, wider models (256, 512) reached lower
    validation accuracy in our runs (they overfit), and Adam at 3e-3 converges in tens of
    epochs where SGD needs hundreds."""

    hidden: int = 64  # the LSTM (and h0) size; the paper: 512
    feature_hidden: int = 32  # each of relu(W_fI f^I), relu(W_fT f^T); the paper: 256
    object_hidden: int = 32  # ours: object token size
    embed_dim: int = 16  # ours: action and object embeddings of the candidate scorer
    scorer_hidden: int = 32  # ours: the candidate scorer's MLP
    dropout: float = 0.1  # ours: chosen on a dev set (extra_train seed 1); the paper: 0
    # training
    epochs: int = 30
    batch_size: int = 32
    optimizer: str = "adam"
    lr: float = 3e-3
    momentum: float = 0.9  # sgd only
    weight_decay: float = 1e-4
    grad_clip: float = 5.0  # SGD at lr 0.1 on an LSTM diverges now and then without it
    # curriculum (eq. 6)
    curriculum: bool = True
    tau_start: float = 0.2
    tau_step: float = 0.2
    curriculum_k: int = 5  # the paper: 100 (with hundreds of epochs)
    # model selection on val: every `eval_every` epochs, with this decoder
    eval_every: int = 5
    select_decoder: str = "constrained"

    def problems(self) -> list[str]:
        problems: list[str] = []
        self._choice(problems, "optimizer", OPTIMIZERS)
        self._choice(problems, "select_decoder", ("greedy", "constrained"))
        sizes = ("hidden", "feature_hidden", "object_hidden", "embed_dim", "scorer_hidden")
        counts = ("epochs", "batch_size", "curriculum_k", "eval_every")
        self._check(problems, sizes + counts, integer=True, minimum=1)
        self._check(problems, ("dropout",), minimum=0, below=1)
        self._check(problems, ("lr",), above=0)
        self._check(problems, ("weight_decay", "momentum", "grad_clip"), minimum=0)
        return problems

    @classmethod
    def paper(cls, **overrides: Any) -> ActionLSTMConfig:
        """The paper's model and schedule (§V, §VI-A)."""
        base: dict[str, Any] = dict(
            hidden=512,
            feature_hidden=256,
            epochs=300,
            batch_size=40,
            optimizer="sgd",
            lr=0.1,
            momentum=0.9,
            weight_decay=5e-4,
            curriculum_k=100,
            select_decoder="greedy",
            dropout=0.0,
        )
        return cls(**{**base, **overrides})
