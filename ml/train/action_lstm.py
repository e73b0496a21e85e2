"""Training the Action-LSTM (and the sequence baselines) with the curriculum of eq. 6.

    result = train_action_lstm(domain, annotated, generated, val, ActionLSTMConfig(), seed=0)
    result.model  # the model with the best validation sequence accuracy, in eval mode

Samples are encoded once into padded tensors; an epoch is a seeded permutation of the samples
the curriculum admits, cut into batches that are trimmed to their longest plan; the loss is
masked where padded. No per-sample Python runs inside an epoch. Model selection: every
`eval_every` epochs the validation split is decoded (select_decoder) and the model with
the best sequence accuracy is kept (ties: the lower teacher-forced validation loss).

Training runs with one torch thread unless `threads` says otherwise (ml/train/context.py
says why).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Sequence
from typing import Any

import torch

from ml.decode import compile_domain, decode
from ml.distill import STOP
from ml.encode.plans import ModelSpec, encode_features, encode_plans, model_spec
from ml.encode.scenes import SceneEncoder
from ml.models import DEFAULT_KIND, build_model, family, kinds_of
from ml.models.config import ActionLSTMConfig
from ml.models.relational import candidate_ids
from ml.samples import PlanSample
from ml.train.context import DEFAULT_THREADS, eval_mode, torch_threads
from ml.train.curriculum import Curriculum
from ml.train.loop import (
    TrainCallbacks,
    TrainResult,
    check_cancel,
    make_optimizer,
    report_epoch,
)


class EncodedSet:
    """Samples as tensors: features (model inputs) and teacher-forcing sequences."""

    def __init__(
        self, domain: Any, spec: ModelSpec, samples: Sequence[PlanSample], distill: float = 0.0
    ) -> None:
        encoder = SceneEncoder(domain.vocabulary)
        self.tasks = [s.task for s in samples]
        self.features = encode_features(domain, encoder, self.tasks, [s.scene for s in samples])
        self.seq = encode_plans(spec, [s.plan for s in samples])
        self.lengths = self.seq["lengths"]
        stop = spec.index.stop
        # The plan as atomic ids padded with stop: what a decoded plan must equal.
        ids = spec.index.ids(self.seq["action"].clamp(min=0), self.seq["object"].clamp(min=0))
        ids = torch.where(self.seq["action"] == spec.n_actions, stop, ids)
        self.target_ids = torch.where(self.seq["action"] < 0, stop, ids)
        self.allowed = self._allowed(domain, spec)
        self.soft = soft_targets(spec, samples, self.seq["atomic"], self.allowed, distill)

    def _allowed(self, domain: Any, spec: ModelSpec) -> torch.Tensor:
        """(N, T, J): which candidates (the AOGs' atomic actions, then stop) the task's AOG
        allows at each step of the plan; everything once a plan has left the grammar. Also
        sets `context_object` (N, T, J): each candidate's graph context (ml.decode)."""
        _, automaton = compile_domain(domain)
        columns = torch.tensor(candidate_ids(spec)[2])
        state = automaton.root_states(self.tasks)  # (N,)
        steps, contexts = [], []
        for t in range(self.target_ids.shape[1]):
            row = automaton.allowed[state.clamp(min=0)][:, columns]  # (N, J)
            steps.append(torch.where((state >= 0)[:, None], row, torch.ones_like(row)))
            # state -1 (off the grammar) reads the dead state 0: no context anywhere
            contexts.append(automaton.context_object[state.clamp(min=0)][:, columns])
            ids = self.target_ids[:, t].clamp(max=automaton.next_state.shape[1] - 1)
            moved = automaton.next_state[state.clamp(min=0), ids]
            state = torch.where(state >= 0, moved, state)
        self.context_object = torch.stack(contexts, dim=1)  # (N, T, J)
        return torch.stack(steps, dim=1)

    def __len__(self) -> int:
        return len(self.tasks)

    def batch(self, idx: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        width = int(self.lengths[idx].max())
        inputs = {k: v[idx] for k, v in self.features.items()}
        inputs["prev_action"] = self.seq["prev_action"][idx, :width]
        inputs["prev_object"] = self.seq["prev_object"][idx, :width]
        inputs["allowed"] = self.allowed[idx, :width]
        inputs["context_object"] = self.context_object[idx, :width]
        targets = {k: self.seq[k][idx, :width] for k in ("action", "object", "atomic")}
        if self.soft is not None:
            targets["soft"] = self.soft[idx, :width]
        return inputs, targets


def soft_targets(
    spec: ModelSpec,
    samples: Sequence[PlanSample],
    atomic: torch.Tensor,
    allowed: torch.Tensor,
    distill: float,
) -> torch.Tensor | None:
    """(N, T, J) training targets over the candidates: the plan's own next action (one-hot),
    mixed for samples with `next_actions` (the teacher's distribution, ml.distill) as
    `distill` x teacher + (1 - distill) x one-hot, restricted to what the grammar allows at
    that step. None when nothing is distilled (the loss then takes the hard labels)."""
    if distill <= 0 or not any(s.next_actions for s in samples):
        return None
    n_cand = allowed.shape[2]
    column = {a: j for j, a in enumerate(spec.atomic_actions)}
    column[STOP] = n_cand - 1
    hard = torch.nn.functional.one_hot(atomic.clamp(min=0), n_cand).float()  # (N, T, J)
    teacher = hard.clone()
    for i, sample in enumerate(samples):
        for t, step in enumerate(sample.next_actions or ()):
            if t >= teacher.shape[1] or atomic[i, t] < 0:
                break
            row = torch.zeros(n_cand)
            for action, p in step:
                if action in column:  # one no AOG holds cannot be a target
                    row[column[action]] = p
            row = row * allowed[i, t]
            if row.sum() > 0:
                teacher[i, t] = row / row.sum()
    mixed = distill * teacher + (1 - distill) * hard
    return mixed * (atomic >= 0)[..., None]  # no target where padded


@torch.no_grad()
def validate(
    model: torch.nn.Module,
    data: EncodedSet,
    automaton: Any,
    index: Any,
    decoder: str,
    batch_size: int = 1024,
) -> dict[str, float]:
    """Sequence accuracy (decoded) and teacher-forced loss on an encoded split."""
    correct = 0
    loss_sum = 0.0
    with eval_mode(model):
        for start in range(0, len(data), batch_size):
            idx = torch.arange(start, min(start + batch_size, len(data)))
            inputs, targets = data.batch(idx)
            _, loss = model(inputs, targets)
            loss_sum += loss.item() * len(idx)
            decoded = decode(
                model,
                {k: v[idx] for k, v in data.features.items()},
                [data.tasks[i] for i in idx.tolist()],
                index,
                decoder=decoder,
                automaton=automaton,
            )
            got, want = decoded.atomic_ids, data.target_ids[idx]
            width = max(got.shape[1], want.shape[1])
            got = torch.nn.functional.pad(got, (0, width - got.shape[1]), value=index.stop)
            want = torch.nn.functional.pad(want, (0, width - want.shape[1]), value=index.stop)
            correct += int((got == want).all(dim=1).sum())
    n = max(len(data), 1)
    return {"val_sequence_accuracy": correct / n, "val_loss": loss_sum / n}


def train_action_lstm(
    domain: Any,
    annotated: Sequence[PlanSample],
    generated: Sequence[PlanSample] = (),
    val: Sequence[PlanSample] = (),
    config: ActionLSTMConfig | None = None,
    seed: int = 0,
    callbacks: TrainCallbacks | None = None,
    *,
    kind: str = DEFAULT_KIND["action_lstm"],
    threads: int | None = None,
) -> TrainResult:
    """Train a sequence model of `kind` on annotated (always) + generated (by curriculum)
    samples; returns the model selected on `val`, its metrics and the per-epoch history.
    Without a config, ours get our defaults and the paper's models the paper's."""
    if family(kind) != "action_lstm":
        raise ValueError(
            f"{kind!r} is no sequence model; kinds: {', '.join(kinds_of('action_lstm'))}"
        )
    if config is None:
        config = ActionLSTMConfig() if kind.endswith("_ours") else ActionLSTMConfig.paper()
    samples = list(annotated) + list(generated)
    if not samples:
        raise ValueError("no training samples: need at least one annotated or generated sample")
    spec = model_spec(domain)
    with torch_threads(threads or DEFAULT_THREADS) as n_threads:
        model = build_model(kind, config, domain, spec=spec, seed=seed)
        train_set = EncodedSet(domain, spec, samples, config.training.distill)
        if kind == "nn":
            model.fit(
                train_set.features["image"],
                train_set.features["task"].argmax(1),
                [s.plan for s in samples],
            )
            model.eval()
            return TrainResult(model, {"threads": n_threads}, [])
        uncertainties = [None] * len(annotated) + [
            s.uncertainty if s.uncertainty is not None else 0.0 for s in generated
        ]
        curriculum = Curriculum(
            config.training.tau_start,
            config.training.tau_step,
            config.training.curriculum_k,
            enabled=config.training.curriculum,
        )
        val_set = EncodedSet(domain, spec, val) if val else None
        index, automaton = compile_domain(domain)
        optimizer = make_optimizer(model, config)
        generator = torch.Generator().manual_seed(seed)
        best: tuple[float, float] | None = None
        best_state: dict[str, torch.Tensor] | None = None
        best_metrics: dict[str, Any] = {}
        history: list[dict[str, Any]] = []
        started = time.perf_counter()
        for epoch in range(config.training.epochs):
            check_cancel(callbacks, epoch)
            included = torch.from_numpy(curriculum.included(uncertainties, epoch))
            pool = torch.nonzero(included).flatten()
            order = pool[torch.randperm(len(pool), generator=generator)]
            model.train()
            loss_sum, steps_sum = 0.0, 0
            for batch_no, start in enumerate(range(0, len(order), config.training.batch_size)):
                if batch_no % 25 == 24:  # a long epoch still answers a cancel within seconds
                    check_cancel(callbacks, epoch)
                idx = order[start : start + config.training.batch_size]
                inputs, targets = train_set.batch(idx)
                _, loss = model(inputs, targets)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                if config.training.grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.training.grad_clip)
                optimizer.step()
                loss_sum += loss.item() * len(idx)
                steps_sum += len(idx)
            if not math.isfinite(loss_sum):
                raise FloatingPointError(
                    f"training diverged at epoch {epoch} (loss {loss_sum}); "
                    f"lower lr ({config.training.lr})"
                )
            entry: dict[str, Any] = {
                "epoch": epoch,
                "loss": loss_sum / max(steps_sum, 1),
                # None without a curriculum (its threshold is infinite; JSON has no Infinity)
                "tau": tau if math.isfinite(tau := curriculum.threshold(epoch)) else None,
                "n_samples": len(pool),
                "seconds": time.perf_counter() - started,
            }
            last = epoch == config.training.epochs - 1
            if val_set is not None and ((epoch + 1) % config.training.eval_every == 0 or last):
                scores = validate(model, val_set, automaton, index, config.training.select_decoder)
                entry.update(scores)
                key = (scores["val_sequence_accuracy"], -scores["val_loss"])
                if best is None or key > best:
                    best = key
                    best_state = copy.deepcopy(model.state_dict())
                    best_metrics = {**scores, "epoch": epoch}
            history.append(entry)
            report_epoch(callbacks, epoch, config.training.epochs, entry["loss"], entry)
        if best_state is not None:
            model.load_state_dict(best_state)
        else:
            best_metrics = {"epoch": config.training.epochs - 1}
        model.eval()
        best_metrics.update(
            threads=n_threads,
            train_seconds=time.perf_counter() - started,
            train_samples=len(samples),
        )
        return TrainResult(model, best_metrics, history)
