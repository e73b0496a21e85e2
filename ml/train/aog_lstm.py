"""Training the AOG-LSTM on annotated or-node choices, with model selection on val.

    from ml.train.aog_lstm import train_aog_lstm
    result = train_aog_lstm(domain, annotated, val, AOGLSTMConfig(), seed=0)
    result.model, result.metrics, result.history

Samples are encoded once into tensors; an epoch is a seeded permutation sliced into
minibatches, so the inner loop has no per-sample Python. After every epoch the history records
the teacher-forced or-node accuracy on the training set and on val, overall and per or-node
label (`train_per_or_node`, `val_per_or_node`): where a model fits, memorises or stalls.
Every `val_every` epochs the model also parses val greedily; the epoch with the best
(sequence accuracy, or-node accuracy, -loss) is kept, or with config.training.select_on="or_node"
(or-node accuracy, sequence accuracy, -loss); checks in the first `select_from` of the epochs
are recorded but do not select. An ensemble trains its members one after
another with seeds seed, seed + 1, ...
"""

from __future__ import annotations

import copy
import time
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import torch
import torch.nn.functional as F

from ml.domain.domain import Domain
from ml.encode.parses import AOGBatch, encode_batch
from ml.encode.plans import IGNORE
from ml.generate import predict_parses
from ml.models import DEFAULT_KIND, build_model, family, kinds_of
from ml.models.aog_lstm import AOGLSTM
from ml.models.config import AOGLSTMConfig
from ml.models.ensemble import AOGLSTMEnsemble
from ml.samples import AnnotatedSample
from ml.train.context import eval_mode, torch_threads
from ml.train.loop import (
    TrainCallbacks,
    TrainResult,
    check_cancel,
    make_optimizer,
    report_epoch,
)
from ml.train.self_paced import paced_nll, threshold_at


def _encode(model: AOGLSTM | AOGLSTMEnsemble, samples: Sequence[AnnotatedSample]):
    return encode_batch(
        model.codec,
        [s.task for s in samples],
        [s.scene for s in samples],
        [s.choices for s in samples],
    )


@torch.inference_mode()
def aog_metrics(
    model: AOGLSTM | AOGLSTMEnsemble,
    samples: Sequence[AnnotatedSample],
    batch_size: int = 1024,
) -> dict[str, Any]:
    """How well the model parses annotated samples.

    - `or_node_accuracy`: per annotated or-node, with the graph pruned by the annotated
      choices before it (teacher forcing), the fraction chosen right;
    - `sequence_accuracy`: the greedy parse (pruned by its own predictions) equals the
      annotation exactly, i.e. the plan is right;
    - `loss`: eq. 2 per or-node; per or-node label and per task breakdowns.
    """
    if not samples:
        return {}
    states = model.states
    correct = total = 0
    loss_sum = 0.0
    per_label: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    per_task: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    seq_correct = 0
    with eval_mode(model):
        for start in range(0, len(samples), batch_size):
            chunk = samples[start : start + batch_size]
            batch, targets = _encode(model, chunk)
            logits, _ = model(batch, targets)
            n = int(batch.mask.sum())
            # per or-node, whatever scale the model trains at (config.training.loss_per)
            loss_sum += float(
                F.cross_entropy(
                    logits.flatten(0, 1), targets.flatten(), ignore_index=IGNORE, reduction="sum"
                )
            )
            hit = (logits.argmax(-1) == targets) & batch.mask
            correct += int(hit.sum())
            total += n
            or_nodes = states.tensors()["or_node"][batch.states].tolist()
            hit_l, mask_l = hit.tolist(), batch.mask.tolist()
            parses = predict_parses(model, [s.task for s in chunk], [s.scene for s in chunk])
            predicted = parses.choices.tolist()
            for i, s in enumerate(chunk):
                aog = model.domain.task(s.task).aog
                for t in range(len(mask_l[i])):
                    if mask_l[i][t]:
                        entry = per_label[aog.or_node_label(or_nodes[i][t])]
                        entry[0] += hit_l[i][t]
                        entry[1] += 1
                k = len(s.choices)
                ok = predicted[i][:k] == list(s.choices) and (
                    len(predicted[i]) == k or predicted[i][k] == -1
                )
                seq_correct += ok
                per_task[s.task][0] += ok
                per_task[s.task][1] += 1
    return {
        "or_node_accuracy": correct / max(total, 1),
        "sequence_accuracy": seq_correct / len(samples),
        "loss": loss_sum / max(total, 1),
        "n_samples": len(samples),
        "n_or_nodes": total,
        "per_or_node": {k: v[0] / v[1] for k, v in sorted(per_label.items())},
        "per_or_node_count": {k: v[1] for k, v in sorted(per_label.items())},
        "per_task_sequence": {k: v[0] / v[1] for k, v in sorted(per_task.items())},
    }


def _selection_key(metrics: dict[str, Any], select_on: str) -> tuple[float, float, float]:
    seq, or_node = metrics["sequence_accuracy"], metrics["or_node_accuracy"]
    first, second = (or_node, seq) if select_on == "or_node" else (seq, or_node)
    return (first, second, -metrics["loss"])


class OrNodeTracker:
    """Teacher-forced or-node accuracy of an encoded set, overall and per or-node label,
    in one forward pass (cheap enough to run after every epoch)."""

    def __init__(
        self, model: AOGLSTM | AOGLSTMEnsemble, tasks: Sequence[str], batch: AOGBatch, targets
    ) -> None:
        self.batch, self.targets = batch, targets
        or_nodes = model.states.tensors()["or_node"][batch.states].tolist()
        mask = batch.mask.tolist()
        index: dict[str, int] = {}
        label = torch.full(batch.states.shape, -1, dtype=torch.long)
        for i, task in enumerate(tasks):
            aog = model.domain.task(task).aog
            for t, real in enumerate(mask[i]):
                if real:
                    name = aog.or_node_label(or_nodes[i][t])
                    label[i, t] = index.setdefault(name, len(index))
        self.labels = list(index)
        self.label = label[batch.mask]  # (n_or_nodes,)
        self.counts = torch.bincount(self.label, minlength=len(self.labels)).clamp(min=1)

    @torch.inference_mode()
    def __call__(self, model: torch.nn.Module) -> tuple[float, dict[str, float]]:
        with eval_mode(model):
            logits, _ = model(self.batch, self.targets)
        hit = (logits.argmax(-1) == self.targets)[self.batch.mask].float()
        per = torch.bincount(self.label, weights=hit, minlength=len(self.labels)) / self.counts
        overall = float(hit.mean()) if len(hit) else 0.0
        return overall, {k: round(float(v), 4) for k, v in zip(self.labels, per, strict=True)}


def _train_member(
    member: AOGLSTM,
    train: AOGBatch,
    targets: torch.Tensor,
    val: Sequence[AnnotatedSample],
    config: AOGLSTMConfig,
    seed: int,
    callbacks: TrainCallbacks | None,
    epoch_offset: int,
    total_epochs: int,
    history: list[dict],
    member_index: int,
    trackers: dict[str, OrNodeTracker],
) -> dict[str, Any]:
    torch.manual_seed(seed)  # dropout draws
    order = torch.Generator().manual_seed(seed)
    optimizer = make_optimizer(member, config)
    # Cosine decay to 5% of lr: a settled model at the end, whatever epoch val selects.
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer,
        lambda e: (
            0.05
            + 0.95
            * 0.5
            * (1 + torch.cos(torch.tensor(torch.pi * e / config.training.epochs)).item())
        ),
    )
    n = len(train)
    lengths = train.mask.sum(1)
    best: tuple[tuple[float, float, float], dict, dict] | None = None
    for epoch in range(1, config.training.epochs + 1):
        check_cancel(callbacks, epoch_offset + epoch)
        member.train()
        perm = torch.randperm(n, generator=order)
        loss_sum, steps = 0.0, 0
        threshold = threshold_at(config.training, epoch)
        hard_down = config.training.hard_down
        paced = threshold is not None or hard_down > 0
        admitted = decided = 0
        for start in range(0, n, config.training.batch_size):
            idx = perm[start : start + config.training.batch_size]
            width = int(lengths[idx].max())  # trim padding to this minibatch's longest parse
            batch = train.index(idx)
            batch = AOGBatch(
                batch.scenes, batch.rows, batch.states[:, :width], batch.mask[:, :width]
            )
            batch_targets = targets[idx, :width]
            logits, loss = member(batch, batch_targets)
            objective = loss
            if paced:
                objective, n_admitted = paced_nll(
                    logits, batch_targets, config.training.loss_per, threshold, hard_down
                )
                admitted += n_admitted
                decided += int((batch_targets != IGNORE).sum())
            optimizer.zero_grad(set_to_none=True)
            objective = objective + member.penalty()
            objective.backward()
            torch.nn.utils.clip_grad_norm_(member.parameters(), config.training.grad_clip)
            optimizer.step()
            loss_sum += float(loss.detach()) * len(idx)
            steps += len(idx)
        scheduler.step()
        record: dict[str, Any] = {
            "member": member_index,
            "epoch": epoch,
            "loss": loss_sum / max(steps, 1),
        }
        if paced:
            record["self_paced_threshold"] = threshold
            record["admitted"] = admitted / max(decided, 1)  # of the decisions, this epoch
        for split, track in trackers.items():
            overall, per_label = track(member)
            record[f"{split}_or_node_accuracy"] = overall
            record[f"{split}_per_or_node"] = per_label
        if val and (epoch % config.training.val_every == 0 or epoch == config.training.epochs):
            metrics = aog_metrics(member, val)
            record.update(
                val_loss=metrics["loss"],
                val_or_node_accuracy=metrics["or_node_accuracy"],
                val_sequence_accuracy=metrics["sequence_accuracy"],
            )
            key = _selection_key(metrics, config.training.select_on)
            eligible = (
                epoch > config.training.select_from * config.training.epochs
                or epoch == config.training.epochs
            )
            if eligible and (best is None or key > best[0]):
                best = (key, copy.deepcopy(member.state_dict()), {**metrics, "epoch": epoch})
        history.append(record)
        report_epoch(
            callbacks,
            epoch_offset + epoch,
            total_epochs,
            record["loss"],
            {k: v for k, v in record.items() if k.startswith("val_") and not isinstance(v, dict)},
        )
    if best is None:  # no val split: the last epoch
        return {"epoch": config.training.epochs}
    member.load_state_dict(best[1])
    return best[2]


def train_aog_lstm(
    domain: Domain,
    annotated: Sequence[AnnotatedSample],
    val: Sequence[AnnotatedSample] = (),
    config: AOGLSTMConfig | None = None,
    seed: int = 0,
    callbacks: TrainCallbacks | None = None,
    *,
    kind: str = DEFAULT_KIND["aog_lstm"],
) -> TrainResult:
    """Train an AOG-LSTM of `kind` (an ensemble when ensemble > 1), select it on val.

    Raises ValueError for no annotations, an unknown task, or choices that are not a parse
    of their task's AOG; TrainingCancelled when the callbacks ask to stop.
    """
    if family(kind) != "aog_lstm":
        raise ValueError(f"{kind!r} is no AOG-LSTM; kinds: {', '.join(kinds_of('aog_lstm'))}")
    config = config or AOGLSTMConfig()
    if not annotated:
        raise ValueError("no annotated samples to train the AOG-LSTM on")
    started = time.perf_counter()
    # One thread unless config.training.threads says otherwise: ml/train/context.py says why.
    with torch_threads(config.training.threads):
        model = build_model(kind, config, domain, seed=seed)
        members = list(model.members) if isinstance(model, AOGLSTMEnsemble) else [model]
        train, targets = _encode(model, list(annotated))
        val = list(val)
        trackers = {"train": OrNodeTracker(model, [s.task for s in annotated], train, targets)}
        if val:
            val_batch, val_targets = _encode(model, val)
            trackers["val"] = OrNodeTracker(model, [s.task for s in val], val_batch, val_targets)
        history: list[dict] = []
        member_metrics = []
        total = config.training.epochs * len(members)
        for k, member in enumerate(members):
            member_train, member_targets = train, targets
            if config.training.bootstrap and len(members) > 1:
                # Bagging: each member sees its own resample (with replacement) of the
                # annotations, so members disagree where the data leaves room to, and the
                # averaged distribution says so.
                draw = torch.Generator().manual_seed(seed + k)
                idx = torch.randint(len(train), (len(train),), generator=draw)
                member_train, member_targets = train.index(idx), targets[idx]
            member_metrics.append(
                _train_member(
                    member,
                    member_train,
                    member_targets,
                    val,
                    config,
                    seed + k,
                    callbacks,
                    k * config.training.epochs,
                    total,
                    history,
                    k,
                    trackers,
                )
            )
        model.eval()
        metrics: dict[str, Any] = dict(aog_metrics(model, val)) if val else {}
        metrics["selected_epochs"] = [m.get("epoch") for m in member_metrics]
        metrics["train_seconds"] = time.perf_counter() - started
        metrics["n_train"] = len(annotated)
        metrics["threads"] = config.training.threads
        assert int((targets != IGNORE).sum()) == int(train.mask.sum())
        return TrainResult(model=model, metrics=metrics, history=history)
