"""The AOG-LSTM (paper eq. 1): chooses a branch at every or-node of a task's AOG, in parse order.

    f_IT = [relu(W_fI f^I), relu(W_fT f^T)];  c0 = 0;  h0 = W_hf f_IT
    [h_t, c_t] = LSTM(W_AOG f^AOG_t, h_{t-1}, c_{t-1})
    p_t = softmax(W_hp h_t + b_p), masked to the branches the t-th or-node has

f^AOG_t is the paper's encoding of the graph pruned by the choices before step t (the
annotated ones in training, the predicted ones at inference). Loss eq. 2: the negative
log-likelihood of the chosen branches, averaged over the or-nodes of the batch.

variant "ours" scores each branch from what the decision is about, with the same inputs
any domain has (ml.encode), and keeps the LSTM only as an option (`lstm_in_scorer`):

- leaf feasibility: per leaf of the task's graph, a logistic model of whether it can be
  carried out, over its object's state (present + attribute one-hots), the states of the
  objects the plan surely involves before it, and the atomic actions that surely precede
  it; an object the scene lacks blocks the steps that involve it (a learnt weight that
  starts there). Soft logic over the AOG turns leaves into subtrees: and = all children
  (product), or = any branch (noisy-or), the graph's own semantics.
- branch score: linear per kind of branch (a single leaf, one kind per primitive action; an
  empty branch; a subtree), in the subtree's feasibility (a positive weight), the distance
  from the branch's first-leaf object to where the agent is now (a learnt pointer over
  "the object of the most recent leaf with action a"), and the state of the object the
  branch is about. L1 keeps these sparse, so one distance or one attribute decides.

Any number of branches works (the score is per branch, masked to the ones an or-node has),
and an unseen task built from the same pieces is scored the same way. Nothing in it knows
the household domain: no threshold, no attribute, no object is named in the code.

Batches come from `encode_batch`; `forward` is teacher forcing, `begin`/`step` decode one
or-node at a time (ml.generate).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.domain import Domain
from ml.domain.scene import Scene
from ml.encode.graphs import GraphTables
from ml.encode.parse_states import ParseStates
from ml.encode.scenes import SceneEncoder, SceneTensors, branch_distances, task_one_hot
from ml.models.aog_logic import aggregate_feasibility
from ml.models.aog_scores import BranchScorer, LeafFeasibility

VARIANTS = ("paper", "ours")
OPTIMIZERS = ("sgd", "adam")
IGNORE = -100  # padding in target tensors
NEG_INF = -1e9  # logit of a branch the or-node does not have
DISTANCE_SCALE = 10.0
ABSENT_DISTANCE = 2.0  # farther than any two points of the image


@dataclass(frozen=True)
class AOGLSTMConfig:
    """Model size and training schedule. `AOGLSTMConfig.paper()` is the paper's setting."""

    variant: str = "ours"
    hidden: int = 256  # LSTM size (the paper: 256)
    feature_hidden: int = 256  # each of relu(W_fI f^I), relu(W_fT f^T), and W_AOG f^AOG
    scorer_hidden: int = 0  # "ours": > 0 adds an MLP of this width to the linear branch score
    lstm_in_scorer: bool = False  # "ours": let h_t into the branch scores
    dropout: float = 0.1
    ensemble: int = 1  # members trained with seeds seed, seed + 1, ...; distributions averaged
    bootstrap: bool = False  # ensemble members train on bootstrap resamples (bagging)
    # training
    epochs: int = 150
    batch_size: int = 40
    optimizer: str = "adam"
    lr: float = 0.05  # "ours" is mostly linear scores that need large weights
    momentum: float = 0.9  # sgd only
    weight_decay: float = 1e-4
    grad_clip: float = 5.0
    l1: float = 3e-4  # "ours": L1 penalty on the leaf feasibility weights (per pair)
    l1_scorer: float = 1e-3  # "ours": L1 penalty on the branch scores' state weights
    val_every: int = 5  # epochs between model-selection checks on val
    threads: int = 1  # torch intra-op threads while training (see ml.train.context)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(
                f"AOGLSTMConfig.variant={self.variant!r}; allowed: {', '.join(VARIANTS)}"
            )
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(
                f"AOGLSTMConfig.optimizer={self.optimizer!r}; allowed: {', '.join(OPTIMIZERS)}"
            )
        positive = (
            "hidden",
            "feature_hidden",
            "ensemble",
            "epochs",
            "batch_size",
            "val_every",
            "threads",
        )
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"AOGLSTMConfig.{name}={value!r}; must be an integer >= 1")
        for name in ("lr", "grad_clip"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AOGLSTMConfig.{name}={getattr(self, name)!r}; must be > 0")
        for name in ("weight_decay", "momentum", "l1", "l1_scorer"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"AOGLSTMConfig.{name}={getattr(self, name)!r}; must be >= 0")
        if not isinstance(self.scorer_hidden, int) or self.scorer_hidden < 0:
            raise ValueError(
                f"AOGLSTMConfig.scorer_hidden={self.scorer_hidden!r}; must be an integer >= 0"
            )
        if not 0 <= self.dropout < 1:
            raise ValueError(f"AOGLSTMConfig.dropout={self.dropout!r}; must be in [0, 1)")

    @classmethod
    def paper(cls, **overrides: Any) -> AOGLSTMConfig:
        """The paper's model and schedule: SGD, momentum 0.9, weight decay 5e-4, batch 40,
        lr 0.1, no dropout, one model."""
        base = dict(
            variant="paper",
            dropout=0.0,
            optimizer="sgd",
            lr=0.1,
            weight_decay=5e-4,
            batch_size=40,
            ensemble=1,
        )
        return cls(**{**base, **overrides})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AOGLSTMConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"AOGLSTMConfig: unknown fields {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        return cls(**data)


@dataclass
class AOGBatch:
    """What the AOG-LSTM reads: scenes, tasks, and per sample its parse states in order."""

    scenes: SceneTensors
    rows: torch.Tensor  # (B,) task rows (GraphTables order)
    states: torch.Tensor  # (B, T) ParseStates ids; padded with the sample's first state
    mask: torch.Tensor  # (B, T) bool, real or-node steps

    def __len__(self) -> int:
        return self.rows.shape[0]

    def index(self, idx: torch.Tensor) -> AOGBatch:
        return AOGBatch(self.scenes.index(idx), self.rows[idx], self.states[idx], self.mask[idx])


class DomainCodec:
    """A domain's encoders (scenes, graphs, parse states), shared by the members of an ensemble
    so that states and scene rows are numbered and cached once."""

    def __init__(self, domain: Domain) -> None:
        self.domain = domain
        self.scenes = SceneEncoder(domain.vocabulary)
        self.tables = GraphTables(domain)
        self.states = ParseStates(self.tables)
        # Few states per task (a few hundred in all for the household graphs): number them
        # all up front, so that decoding is table lookups and tensors never grow mid-batch.
        self.states.expand_all()

    def task_rows(self, tasks: Sequence[str]) -> torch.Tensor:
        return torch.tensor(self.domain.task_rows(tasks), dtype=torch.long)


def encode_batch(
    codec: DomainCodec,
    tasks: Sequence[str],
    scenes: Sequence[Scene],
    choices: Sequence[Sequence[int]] | None = None,
) -> tuple[AOGBatch, torch.Tensor | None]:
    """Encode samples once (a step of its own): the batch and, given choices, targets (B, T).

    Without choices the batch holds only each sample's first state (for decoding).
    """
    rows = codec.task_rows(tasks)
    scene_tensors = codec.scenes.encode(scenes)
    if choices is None:
        first = [codec.states.state(int(r), ()) for r in rows.tolist()]
        states = torch.tensor(first, dtype=torch.long).unsqueeze(1)
        return AOGBatch(
            scene_tensors, rows, states, torch.ones_like(states, dtype=torch.bool)
        ), None
    for task, c in zip(tasks, choices, strict=True):
        codec.domain.task(task).aog.validate_choices(list(c))
    pairs = zip(rows.tolist(), choices, strict=True)
    seqs = [codec.states.sequence(int(r), list(c)) for r, c in pairs]
    width = max((len(s) for s in seqs), default=1)
    states = torch.zeros(len(seqs), width, dtype=torch.long)
    targets = torch.full((len(seqs), width), IGNORE, dtype=torch.long)
    for i, (seq, c) in enumerate(zip(seqs, choices, strict=True)):
        states[i, :] = seq[0]
        states[i, : len(seq)] = torch.tensor(seq)
        targets[i, : len(c)] = torch.tensor(list(c))
    return AOGBatch(scene_tensors, rows, states, targets != IGNORE), targets


class ImageTaskEncoder(nn.Module):
    """h0 = W_hf [relu(W_fI f^I), relu(W_fT f^T)] (eq. 1)."""

    def __init__(self, image_dim: int, n_tasks: int, config: AOGLSTMConfig) -> None:
        super().__init__()
        self.image = nn.Linear(image_dim, config.feature_hidden)
        self.task = nn.Linear(n_tasks, config.feature_hidden)
        self.h0 = nn.Linear(2 * config.feature_hidden, config.hidden)
        self.dropout = nn.Dropout(config.dropout)

    def forward(self, image: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        f_it = torch.cat([F.relu(self.image(image)), F.relu(self.task(task))], dim=-1)
        return self.h0(self.dropout(f_it))  # (B, hidden)


class AOGLSTM(nn.Module):
    kind = "aog_lstm"

    def __init__(self, config: AOGLSTMConfig, domain: Domain, codec: DomainCodec | None = None):
        super().__init__()
        self.config = config
        self.codec = codec or DomainCodec(domain)
        self.domain = domain
        tables = self.codec.tables
        self.tables = tables
        self.n_tasks = domain.n_tasks
        self.max_branches = tables.max_branches
        for name, value in tables.tensors().items():
            self.register_buffer(name, value, persistent=False)
        self.dropout = nn.Dropout(config.dropout)
        if self.uses_lstm:  # "ours" without lstm_in_scorer carries no unused weights
            self.encoder = ImageTaskEncoder(self.codec.scenes.image_dim, domain.n_tasks, config)
            self.aog_input = nn.Linear(self.codec.states.encoder.dim, config.feature_hidden)
            self.lstm = nn.LSTM(config.feature_hidden, config.hidden, batch_first=True)
        # "ours" reads the object rows' present flag and attribute one-hots (not the boxes:
        # where an object is matters through distances only).
        self.state_dim = 1 + sum(len(v) for _, v in domain.vocabulary.feature_groups)
        if config.variant == "paper":
            self.head = nn.Linear(config.hidden, self.max_branches)  # W_hp, b_p
        else:
            classes = set(domain.vocabulary.class_names)
            is_class = torch.tensor(
                [o in classes for o in domain.vocabulary.object_tokens], dtype=torch.float32
            )
            self.feasibility = LeafFeasibility(tables, self.state_dim, is_class)
            self.scorer = BranchScorer(tables, self.state_dim, config)

    @property
    def states(self) -> ParseStates:
        return self.codec.states

    @property
    def uses_lstm(self) -> bool:
        return self.config.variant == "paper" or self.config.lstm_in_scorer

    # -- the parts shared by teacher forcing and decoding ---------------------------------

    def begin(self, batch: AOGBatch) -> dict[str, Any]:
        """Per-sample context computed once: h0, c0, and for "ours" the subtree feasibility."""
        ctx: dict[str, Any] = {"rows": batch.rows, "scenes": batch.scenes}
        if self.uses_lstm:
            task = task_one_hot(self.task_number[batch.rows], self.n_tasks)
            h0 = self.encoder(batch.scenes.image, task)  # (B, hidden)
            ctx["hc"] = (h0.unsqueeze(0), torch.zeros_like(h0).unsqueeze(0))
        if self.config.variant == "ours":
            objects = batch.scenes.objects[..., : self.state_dim]  # (B, n, s)
            state = torch.cat([objects, objects.new_zeros(len(batch), 1, self.state_dim)], 1)
            rows = batch.rows
            logit = self.feasibility(
                state,
                self.leaf_action[rows],
                self.leaf_object[rows],
                self.leaf_preceding[rows],
                self.leaf_context[rows],
            )  # (B, L)
            buffers = dict(self.named_buffers())
            ctx["feasibility"] = aggregate_feasibility(self.tables, buffers, rows, logit)
            ctx["object_state"] = state
        return ctx

    def _scores(
        self, ctx: dict[str, Any], states: torch.Tensor, h: torch.Tensor | None
    ) -> torch.Tensor:
        """Branch logits (B, T, n_b) for states (B, T) and LSTM outputs h (B, T, hidden)."""
        table = self.states.tensors()
        n_branches = table["n_branches"][states]  # (B, T)
        valid = torch.arange(self.max_branches) < n_branches.unsqueeze(-1)  # (B, T, n_b)
        if self.config.variant == "paper":
            logits = self.head(self.dropout(h))  # (B, T, n_b)
            return logits.masked_fill(~valid, NEG_INF)
        batch, steps = states.shape
        n_b, s = self.max_branches, self.state_dim
        nodes = table["branch_node"][states].view(batch, -1)  # (B, T * n_b)
        feasible = ctx["feasibility"].gather(1, nodes).view(batch, steps, n_b, 1)
        # As log-odds and as a log-probability: the latter saturates at 0 for what can surely
        # be done, so that two feasible alternatives can be compared on the rest (distance)
        # rather than on how sure the model is of each.
        feasible = torch.cat([feasible.clamp(-15, 15), F.logsigmoid(feasible).clamp(min=-15)], -1)
        feasible = feasible / 5  # to the scale of the other inputs
        scenes: SceneTensors = ctx["scenes"]
        first_object = table["first_object"][states]  # (B, T, n_b)
        last_object = table["last_object"][states]  # (B, T, n_a)
        dist = branch_distances(
            _repeat_scenes(scenes, steps), first_object.flatten(0, 1), last_object.flatten(0, 1)
        ).view(batch, steps, n_b, -1)  # (B, T, n_b, n_a + 1)
        # Decisions turn on differences of a few hundredths of the image: scale distances up
        # so that a linear score reaches a confident margin with weights of moderate size.
        # An absent object is far away, not at distance 0 (the scene tensors' convention).
        present = scenes.present.gather(
            1, first_object.flatten(1).clamp(max=scenes.present.shape[1] - 1)
        )
        dist = torch.where(present.view(batch, steps, n_b, 1), dist, ABSENT_DISTANCE)
        dist = dist * DISTANCE_SCALE
        # The state of what the branch is about: its first leaf's object, or, where that is
        # no scene object (pour_away(water)), the object the plan touched last.
        state = ctx["object_state"]  # (B, n + 1, s)
        first_state = state.gather(1, first_object.view(batch, -1, 1).expand(-1, -1, s))
        first_state = first_state.view(batch, steps, n_b, s)
        previous = table["last_leaf_object"][states]  # (B, T)
        prev_state = state.gather(1, previous.unsqueeze(-1).expand(-1, -1, s))  # (B, T, s)
        in_scene = first_state[..., :1] > 0  # the present flag
        x = torch.where(in_scene, first_state, prev_state.unsqueeze(2))  # (B, T, n_b, s)
        kind = self.scorer.kinds(table["branch_kind"][states], table["first_action"][states])
        hidden = None
        if h is not None and self.config.lstm_in_scorer:
            hidden = self.dropout(h).unsqueeze(2).expand(-1, -1, n_b, -1)
        logits = self.scorer(feasible, dist, x, kind, hidden)  # (B, T, n_b)
        return logits.masked_fill(~valid, NEG_INF)

    def l1_penalty(self) -> torch.Tensor:
        """The weighted sums of |w| over the linear parts of "ours" (zero for "paper"): most
        decisions turn on one or two inputs, and a sparse score finds which. (Without it, an
        attribute that happens to separate a few training cases shifts a distance threshold
        by a few hundredths: exactly the margin the benchmark's decisions keep.)"""
        if self.config.variant == "paper":
            return torch.zeros(())
        config = self.config
        return config.l1 * self.feasibility.l1() + config.l1_scorer * self.scorer.l1()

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
            loss = F.cross_entropy(logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE)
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


def _repeat_scenes(scenes: SceneTensors, steps: int) -> SceneTensors:
    """Each scene repeated for its T steps, batch-major: (B * T, ...) views where possible."""
    if steps == 1:
        return scenes
    distances = scenes.distances.unsqueeze(1).expand(-1, steps, -1, -1).flatten(0, 1)
    return SceneTensors(scenes.image, scenes.objects, scenes.present, scenes.positions, distances)


class AOGLSTMEnsemble(nn.Module):
    """Members trained with different seeds; the or-node distribution is their average.

    Averaging the members' probabilities also calibrates the uncertainty: where members
    disagree, the averaged distribution is flatter, and its entropy higher.
    """

    kind = "aog_lstm"

    def __init__(self, members: Sequence[AOGLSTM]) -> None:
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one member")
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
    config: AOGLSTMConfig, domain: Domain, seed: int = 0
) -> AOGLSTM | AOGLSTMEnsemble:
    """A freshly initialised model (an ensemble when config.ensemble > 1), seeded."""
    codec = DomainCodec(domain)
    members = []
    for k in range(config.ensemble):
        torch.manual_seed(seed + k)
        members.append(AOGLSTM(config, domain, codec))
    return members[0] if config.ensemble == 1 else AOGLSTMEnsemble(members)
