"""The Action-LSTM (paper eq. 5): predicts a task's atomic-action sequence from scene and task.

    f_IT = [relu(W_fI f^I), relu(W_fT f^T)];  h0 = W_hf f_IT (512-d);  c0 = 0
    [h_t, c_t] = LSTM(f^A_t, h_{t-1}, c_{t-1});  f^A_t = one-hot(a_{t-1}) ++ one-hot(o_{t-1})
    p(a_t) = softmax(W_ah h_t + b_a);  p(o_t) = softmax(W_oh h_t + b_o)

The first input is the start token, the last target the stop token (one extra class on each
head). Loss eq. 6-7: the negative log-likelihood of action and object at every step, averaged
over the steps of the batch (eq. 6 sums; the mean only rescales the learning rate).

variant "paper" is the above. variant "ours" adds what the paper's features leave for the LSTM
to find alone: every object as a token of its own (its features plus its distance to the
agent and to each other object, from ml.features), an object encoder pooled into h0, and
multi-head attention from each step's hidden state to the object tokens, whose result joins
h_t in an MLP head. Nothing in it knows the household domain.

Training and the decoders (ml.decode) use `forward` and `begin`/`step` respectively.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.scene import image_feature_dim

VARIANTS = ("paper", "ours")
OPTIMIZERS = ("sgd", "adam")
IGNORE = -100  # padding in target tensors


@dataclass(frozen=True)
class ModelSpec:
    """The vocabulary and feature sizes a sequence model was built for (stored in checkpoints)."""

    action_tokens: tuple[str, ...]
    object_tokens: tuple[str, ...]
    atomic_actions: tuple[str, ...]  # every leaf of every AOG, "action(object)"; the joint head
    image_dim: int
    task_dim: int
    object_dim: int = 0  # per-object token size ("ours"); 0 = no object tokens
    n_slots: int = 0
    max_plan_len: int = 0

    @property
    def n_actions(self) -> int:
        return len(self.action_tokens)

    @property
    def n_objects(self) -> int:
        return len(self.object_tokens)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelSpec:
        known = {f.name for f in fields(cls)}
        return cls(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        )


@dataclass(frozen=True)
class ActionLSTMConfig:
    """Model size and training schedule. Defaults: the paper where it says, ours where not."""

    variant: str = "paper"
    hidden: int = 512  # the LSTM (and h0) size
    feature_hidden: int = 256  # each of relu(W_fI f^I), relu(W_fT f^T)
    object_hidden: int = 128  # "ours": object token size
    attention_heads: int = 4  # "ours"
    dropout: float = 0.0
    # training
    epochs: int = 300
    batch_size: int = 40
    optimizer: str = "sgd"
    lr: float = 0.1
    momentum: float = 0.9
    weight_decay: float = 5e-4
    grad_clip: float = 5.0  # SGD at lr 0.1 on an LSTM diverges now and then without it
    # curriculum (eq. 6)
    curriculum: bool = True
    tau_start: float = 0.2
    tau_step: float = 0.2
    curriculum_k: int = 100
    # model selection on val: every `eval_every` epochs, with this decoder
    eval_every: int = 5
    select_decoder: str = "greedy"

    def __post_init__(self) -> None:
        problems = []
        if self.variant not in VARIANTS:
            problems.append(f"variant {self.variant!r} (allowed: {', '.join(VARIANTS)})")
        if self.optimizer not in OPTIMIZERS:
            problems.append(f"optimizer {self.optimizer!r} (allowed: {', '.join(OPTIMIZERS)})")
        if self.select_decoder not in ("greedy", "constrained"):
            problems.append(
                f"select_decoder {self.select_decoder!r} (allowed: greedy, constrained)"
            )
        for name in ("hidden", "feature_hidden", "object_hidden", "attention_heads"):
            if getattr(self, name) < 1:
                problems.append(f"{name} {getattr(self, name)} (must be >= 1)")
        for name in ("epochs", "batch_size", "curriculum_k", "eval_every"):
            if getattr(self, name) < 1:
                problems.append(f"{name} {getattr(self, name)} (must be >= 1)")
        if not 0.0 <= self.dropout < 1.0:
            problems.append(f"dropout {self.dropout} (must be in [0, 1))")
        if self.lr <= 0:
            problems.append(f"lr {self.lr} (must be > 0)")
        if self.weight_decay < 0 or self.momentum < 0 or self.grad_clip < 0:
            problems.append("weight_decay, momentum and grad_clip must be >= 0")
        if self.variant == "ours" and self.object_hidden % self.attention_heads:
            problems.append(
                f"object_hidden {self.object_hidden} must be a multiple of "
                f"attention_heads {self.attention_heads}"
            )
        if problems:
            raise ValueError("ActionLSTMConfig: bad " + "; bad ".join(problems))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ActionLSTMConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"ActionLSTMConfig: unknown fields {', '.join(unknown)}; "
                f"allowed: {', '.join(sorted(known))}"
            )
        return cls(**data)


def model_spec(domain: Any) -> ModelSpec:
    """The spec of a sequence model for `domain`: its tokens, AOG leaves and feature sizes."""
    from ml.features import object_row_dim

    vocab = domain.vocabulary
    leaves = sorted({str(a) for t in domain.tasks.values() for a in t.aog.leaves()})
    n_slots = len(vocab.object_tokens) + 1  # every object token, then the agent
    return ModelSpec(
        action_tokens=tuple(vocab.action_tokens),
        object_tokens=tuple(vocab.object_tokens),
        atomic_actions=tuple(leaves),
        image_dim=image_feature_dim(vocab),
        task_dim=domain.n_tasks,
        object_dim=object_row_dim(vocab) + 2 * n_slots,
        n_slots=n_slots,
        max_plan_len=max(len(p) for t in domain.tasks.values() for p in t.aog.parse_plans()),
    )


def encode_features(
    domain: Any, scene_encoder: Any, tasks: Sequence[str], scenes: Sequence[Any]
) -> dict[str, torch.Tensor]:
    """What every sequence model reads for a batch of (task, scene): image f^I (B, dim_I),
    task f^T (B, n_tasks), and for "ours" one token per object slot and the agent (B, K, d)
    with its mask (B, K) and the centre distances (B, K, K)."""
    from ml.features import task_one_hot

    scene = scene_encoder.encode(scenes)
    try:
        numbers = torch.tensor([domain.tasks[t].index for t in tasks], dtype=torch.long)
    except KeyError as exc:
        raise ValueError(
            f"unknown task {exc.args[0]!r}; tasks: {', '.join(domain.tasks)}"
        ) from None
    batch, n = scene.present.shape
    # Token k = object token k (a fixed slot per class), token n = the agent; each carries its
    # row of distances to every other token and a one-hot of which token it is.
    rows = torch.cat([scene.objects, scene.objects.new_zeros(batch, 1, scene.objects.shape[-1])], 1)
    identity = torch.eye(n + 1).expand(batch, n + 1, n + 1)
    mask = torch.cat([scene.present, scene.present.new_ones(batch, 1)], dim=1)
    return {
        "image": scene.image,
        "task": task_one_hot(numbers, domain.n_tasks),
        "objects": torch.cat([rows, scene.distances, identity], dim=-1),
        "object_mask": mask,
        "distances": scene.distances,
    }


def encode_plans(spec: ModelSpec, plans: Sequence[Sequence[Any]]) -> dict[str, torch.Tensor]:
    """Teacher-forcing tensors (N, L + 1), L = the longest plan: prev_action/prev_object (the
    start token, then the plan), targets action/object/atomic (the plan, then stop; IGNORE
    after), and lengths (N,) = plan length + 1 (the stop step)."""
    n_obj = spec.n_objects
    atomic_pos = {a: i for i, a in enumerate(spec.atomic_actions)}
    width = max((len(p) for p in plans), default=0) + 1
    shape = (len(plans), width)
    prev_a = torch.full(shape, spec.n_actions, dtype=torch.long)  # start token = n_actions
    prev_o = torch.full(shape, n_obj, dtype=torch.long)
    tgt_a = torch.full(shape, IGNORE, dtype=torch.long)
    tgt_o = torch.full(shape, IGNORE, dtype=torch.long)
    tgt_j = torch.full(shape, IGNORE, dtype=torch.long)
    lengths = torch.zeros(len(plans), dtype=torch.long)
    for i, plan in enumerate(plans):
        a_ids, o_ids, j_ids = [], [], []
        for step in plan:
            try:
                a_ids.append(spec.action_tokens.index(step.action))
                o_ids.append(spec.object_tokens.index(step.object))
            except ValueError:
                raise ValueError(f"plan step {step} is outside the model's vocabulary") from None
            # An atomic action no AOG has (possible in a hand-made plan) only the joint head
            # cannot learn: it is ignored there.
            j_ids.append(atomic_pos.get(str(step), IGNORE))
        k = len(plan)
        prev_a[i, 1 : k + 1] = torch.tensor(a_ids, dtype=torch.long)
        prev_o[i, 1 : k + 1] = torch.tensor(o_ids, dtype=torch.long)
        tgt_a[i, :k], tgt_o[i, :k], tgt_j[i, :k] = (
            torch.tensor(a_ids, dtype=torch.long),
            torch.tensor(o_ids, dtype=torch.long),
            torch.tensor(j_ids, dtype=torch.long),
        )
        tgt_a[i, k], tgt_o[i, k], tgt_j[i, k] = spec.n_actions, n_obj, len(spec.atomic_actions)
        lengths[i] = k + 1
    return {
        "prev_action": prev_a,
        "prev_object": prev_o,
        "action": tgt_a,
        "object": tgt_o,
        "atomic": tgt_j,
        "lengths": lengths,
    }


def factored_scores(action_logits: torch.Tensor, object_logits: torch.Tensor) -> torch.Tensor:
    """(batch, A*O + 1) log-scores of the decoders: log p(a) + log p(o) for every pair (eq. 4's
    independence), the stop column log p(stop) + log p(stop)."""
    action_lp = F.log_softmax(action_logits, dim=-1)  # (batch, A + 1)
    object_lp = F.log_softmax(object_logits, dim=-1)  # (batch, O + 1)
    pairs = action_lp[:, :-1, None] + object_lp[:, None, :-1]  # (batch, A, O)
    stop = action_lp[:, -1] + object_lp[:, -1]
    return torch.cat([pairs.flatten(1), stop[:, None]], dim=1)


class SceneTaskEncoder(nn.Module):
    """Eq. 5's first two lines: f^I and f^T to h0 (plus, for "ours", pooled object tokens)."""

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec, object_dim: int = 0) -> None:
        super().__init__()
        self.image = nn.Linear(spec.image_dim, config.feature_hidden)
        self.task = nn.Linear(spec.task_dim, config.feature_hidden)
        self.h0 = nn.Linear(2 * config.feature_hidden + 2 * object_dim, config.hidden)

    def forward(
        self, features: dict[str, torch.Tensor], pooled: torch.Tensor | None = None
    ) -> torch.Tensor:
        f_it = [F.relu(self.image(features["image"])), F.relu(self.task(features["task"]))]
        if pooled is not None:
            f_it.append(pooled)
        return self.h0(torch.cat(f_it, dim=-1))  # (batch, hidden)


class ObjectTokens(nn.Module):
    """ "ours": each scene object (features + relations) as a token; masked mean/max pooled."""

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec) -> None:
        super().__init__()
        d = config.object_hidden
        self.encode = nn.Sequential(
            nn.Linear(spec.object_dim, d), nn.ReLU(), nn.Linear(d, d), nn.ReLU()
        )

    def forward(self, features: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        mask = features["object_mask"]  # (batch, slots) bool
        tokens = self.encode(features["objects"]) * mask[..., None]  # (batch, slots, d)
        count = mask.sum(dim=1, keepdim=True).clamp(min=1)
        mean = tokens.sum(dim=1) / count
        peak = tokens.masked_fill(~mask[..., None], -1e4).amax(dim=1)
        peak = torch.where(mask.any(dim=1, keepdim=True), peak, torch.zeros_like(peak))
        return tokens, torch.cat([mean, peak], dim=-1)  # (batch, slots, d), (batch, 2d)


class ActionLSTM(nn.Module):
    """Two heads (primitive action, object), each with a stop class, over an LSTM of `hidden`."""

    kind = "action_lstm"

    def __init__(self, config: ActionLSTMConfig, spec: ModelSpec) -> None:
        super().__init__()
        self.config, self.spec = config, spec
        self.n_in_actions = spec.n_actions + 1  # + start
        self.n_in_objects = spec.n_objects + 1
        self.ours = config.variant == "ours"
        if self.ours and spec.object_dim <= 0:
            raise ValueError("variant 'ours' needs object tokens: spec.object_dim is 0")
        object_dim = config.object_hidden if self.ours else 0
        self.objects = ObjectTokens(config, spec) if self.ours else None
        self.encoder = SceneTaskEncoder(config, spec, object_dim)
        # "ours" also feeds each step the previous object's distances to every token (the start
        # token's row is the agent's): where the plan just was, relative to everything else.
        n_in = self.n_in_actions + self.n_in_objects + (spec.n_slots if self.ours else 0)
        self.rnn = self._make_rnn(n_in, config.hidden)
        self.drop = nn.Dropout(config.dropout)
        head_in = config.hidden
        if self.ours:
            self.query = nn.Linear(config.hidden, object_dim)
            self.attention = nn.MultiheadAttention(
                object_dim, config.attention_heads, batch_first=True
            )
            head_in = config.hidden + object_dim
            self.trunk: nn.Module = nn.Sequential(nn.Linear(head_in, config.hidden), nn.ReLU())
            head_in = config.hidden
        else:
            self.trunk = nn.Identity()
        self._make_heads(head_in)

    # -- the parts subclasses (baselines) replace ------------------------------------------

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
        action_logits, object_logits = logits
        loss_a = F.cross_entropy(
            action_logits.flatten(0, 1), targets["action"].flatten(), ignore_index=IGNORE
        )
        loss_o = F.cross_entropy(
            object_logits.flatten(0, 1), targets["object"].flatten(), ignore_index=IGNORE
        )
        return loss_a + loss_o

    def _scores(self, logits: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return factored_scores(logits[0], logits[1])

    # -- shared ---------------------------------------------------------------------------

    def _inputs(
        self, prev_action: torch.Tensor, prev_object: torch.Tensor, context: Any
    ) -> torch.Tensor:
        parts = [
            F.one_hot(prev_action, self.n_in_actions).float(),
            F.one_hot(prev_object, self.n_in_objects).float(),
        ]
        if self.ours:
            distances = context[2]  # (batch, K, K); row n_objects (the start token) = agent
            rows = prev_object.clamp(max=distances.shape[1] - 1)
            parts.append(
                distances.gather(1, rows[..., None].expand(*rows.shape, distances.shape[2]))
            )
        return torch.cat(parts, dim=-1)  # (batch, steps, n_in)

    def _context(self, features: dict[str, torch.Tensor]) -> tuple[torch.Tensor, Any]:
        """h0 and what the heads attend to (object tokens and their padding mask)."""
        if self.ours:
            tokens, pooled = self.objects(features)
            h0 = self.encoder(features, pooled)
            # An empty scene still needs one key to attend to: let it see the padding slot 0.
            pad = ~features["object_mask"]
            pad = pad & pad.sum(dim=1, keepdim=True).lt(pad.shape[1])
            return h0, (tokens, pad, features["distances"])
        return self.encoder(features), None

    def _head_input(self, out: torch.Tensor, context: Any) -> torch.Tensor:
        out = self.drop(out)
        if not self.ours:
            return out
        tokens, pad, _ = context
        attended, _ = self.attention(
            self.query(out), tokens, tokens, key_padding_mask=pad, need_weights=False
        )  # (batch, steps, object_hidden)
        return self.drop(self.trunk(torch.cat([out, attended], dim=-1)))

    def forward(
        self, batch: dict[str, torch.Tensor], targets: dict[str, torch.Tensor] | None = None
    ) -> tuple[tuple[torch.Tensor, ...], torch.Tensor | None]:
        """Teacher forcing: `batch` holds the features and prev_action/prev_object (batch, steps)
        (start token first); `targets` action/object (batch, steps), IGNORE where padded."""
        h0, context = self._context(batch)
        h0 = self.drop(h0)
        x = self._inputs(batch["prev_action"], batch["prev_object"], context)
        out, _ = self.rnn(x, self._initial_state(h0))  # (batch, steps, hidden)
        logits = self._logits(self._head_input(out, context))
        loss = self._loss(logits, targets) if targets is not None else None
        return logits, loss

    # -- the decoders' step interface (ml.decode) ------------------------------------------

    def begin(self, features: dict[str, torch.Tensor]) -> Any:
        h0, context = self._context(features)
        return (self._initial_state(h0), context)

    def step(
        self, state: Any, prev_action: torch.Tensor, prev_object: torch.Tensor
    ) -> tuple[torch.Tensor, Any]:
        rnn_state, context = state
        x = self._inputs(prev_action[:, None], prev_object[:, None], context)  # (batch, 1, n_in)
        out, rnn_state = self.rnn(x, rnn_state)  # (batch, 1, hidden)
        logits = self._logits(self._head_input(out, context))
        return self._scores(tuple(t[:, 0] for t in logits)), (rnn_state, context)
