"""A plain MLP classifier of or-node decisions on the paper's features: what the annotations
teach a model without the paper AOG-LSTM's LSTM, its graph encoding or its training.

    python -m ml.household.benchmark.or_node_mlp --test
    python -m ml.household.benchmark.or_node_mlp --test --extra 2600 --noise 0

One MLP scores the branches of every or-node from [f^I, f^T, which or-node, the choices so
far]: the or-node as a one-hot of its label (Reach(cup), EmptyCup, ... shared across tasks)
and the choices so far as a multi-hot of (or-node label, branch) pairs. It is trained on the
or-node decisions of the 215 annotations (seed 0's train split; `--extra N` adds N
oracle-annotated `extra_train` samples), and plans by walking the task's AOG with its argmax,
scored by ml.metrics.evaluate exactly as the paper AOG-LSTM is (the decoder "aog"). It is a
probe for the "≥ 30% of test planned right" target, kept because docs/benchmark.md cites it,
and never served: it takes the AOG-LSTM's place in the planner by subclassing it.

A run is a few seconds of CPU (20 s with `--extra 2600`). The epoch is chosen on val
(teacher-forced or-node accuracy, then the greedy parse's sequence accuracy); test and
test_unseen are scored once, after the choice.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from ml.domain.domain import Domain
from ml.encode.parses import encode_batch
from ml.encode.plans import IGNORE
from ml.encode.scenes import task_one_hot
from ml.household import load_household
from ml.household.benchmark.paper_config import answer_in_input
from ml.household.benchmark.schedule import to_annotated
from ml.household.dataset import build_samples, extra_train
from ml.metrics import evaluate
from ml.models.aog_lstm import AOGLSTM, NEG_INF
from ml.models.config import AOGLSTMConfig
from ml.samples import AnnotatedSample
from ml.train.context import torch_threads


@dataclass(frozen=True)
class OrNodeMLPParams:
    """The probe's training. Noise of std 0.3 on f^I was best on val (seed 0) among 0, 0.3,
    0.5 and 1.0, as it is for the paper AOG-LSTM (docs/benchmark.md, diagnosis 10)."""

    hidden: int = 256
    layers: int = 1
    lr: float = 1e-3  # Adam
    weight_decay: float = 0.0
    batch_size: int = 64
    epochs: int = 150
    noise: float = 0.3  # std of Gaussian noise on f^I while training
    check_every: int = 10  # epochs between selection checks on val


class OrNodeMLP(AOGLSTM):
    """Branch logits = MLP([f^I, f^T, or-node one-hot, (or-node, branch) multi-hot]), masked
    to the branches the or-node has. No LSTM: a decision sees the plan so far only through
    the multi-hot of the choices made."""

    def __init__(self, domain: Domain, params: OrNodeMLPParams) -> None:
        self.params = params
        super().__init__(AOGLSTMConfig.paper(), domain)

    @property
    def uses_lstm(self) -> bool:
        return False

    def _make_scorer(self, config: AOGLSTMConfig, domain: Domain) -> None:
        states = self.codec.states
        or_nodes = states.tensors()["or_node"].tolist()
        aogs = [domain.task(name).aog for name in self.tables.task_names]
        keys = [states.key(s) for s in range(len(states))]
        labels: dict[str, int] = {}
        label_of = [
            labels.setdefault(aogs[row].or_node_label(or_nodes[s]), len(labels))
            for s, (row, _) in enumerate(keys)
        ]
        pairs: dict[tuple[int, int], int] = {}
        made: list[list[int]] = []
        for row, prefix in keys:
            passed = states.sequence(row, list(prefix)) if prefix else []
            made.append(
                [
                    pairs.setdefault((label_of[q], b), len(pairs))
                    for q, b in zip(passed, prefix, strict=True)
                ]
            )
        features = torch.zeros(len(keys), len(labels) + len(pairs))
        for s, chosen in enumerate(made):
            features[s, label_of[s]] = 1.0
            features[s, [len(labels) + p for p in chosen]] = 1.0
        self.register_buffer("state_features", features, persistent=False)
        width = self.codec.scenes.image_dim + domain.n_tasks + features.shape[1]
        layers: list[nn.Module] = []
        for _ in range(self.params.layers):
            layers += [nn.Linear(width, self.params.hidden), nn.ReLU()]
            width = self.params.hidden
        layers.append(nn.Linear(width, self.max_branches))
        self.mlp = nn.Sequential(*layers)

    def _scores(
        self, ctx: dict[str, Any], states: torch.Tensor, h: torch.Tensor | None
    ) -> torch.Tensor:
        image = ctx["scenes"].image
        if self.training and self.params.noise > 0:
            image = image + self.params.noise * torch.randn_like(image)
        task = task_one_hot(self.task_number[ctx["rows"]], self.n_tasks)
        batch, steps = states.shape
        x = torch.cat(
            [
                image.unsqueeze(1).expand(batch, steps, -1),
                task.unsqueeze(1).expand(batch, steps, -1),
                self.state_features[states],
            ],
            dim=-1,
        )
        return self.mlp(x).masked_fill(~self._valid(states), NEG_INF)


def _encoded(model: OrNodeMLP, samples: Sequence[AnnotatedSample]):
    return encode_batch(
        model.codec,
        [s.task for s in samples],
        [s.scene for s in samples],
        [s.choices for s in samples],
    )


@torch.no_grad()
def or_node_accuracy(model: OrNodeMLP, batch: Any, targets: torch.Tensor) -> float:
    """Teacher-forced: the fraction of annotated or-node decisions chosen right."""
    model.eval()
    logits, _ = model(batch, targets)
    return float(((logits.argmax(-1) == targets) & batch.mask).sum() / batch.mask.sum())


def train_or_node_mlp(
    domain: Domain,
    train: Sequence[Any],
    val: Sequence[Any],
    params: OrNodeMLPParams,
    seed: int = 0,
) -> tuple[OrNodeMLP, dict[str, Any]]:
    """Train on the or-node decisions of `train` (PlanSamples); choose the epoch on `val`."""
    torch.manual_seed(seed)  # the initial weights and the noise draws
    model = OrNodeMLP(domain, params)
    train_batch, train_targets = _encoded(model, to_annotated(domain, train))
    val_batch, val_targets = _encoded(model, to_annotated(domain, val))
    optimizer = torch.optim.Adam(model.parameters(), lr=params.lr, weight_decay=params.weight_decay)
    order = torch.Generator().manual_seed(seed)
    history: list[dict[str, float]] = []
    best: tuple[tuple[float, float], dict, int] | None = None
    for epoch in range(1, params.epochs + 1):
        model.train()
        perm = torch.randperm(len(train_batch), generator=order)
        for start in range(0, len(perm), params.batch_size):
            idx = perm[start : start + params.batch_size]
            logits, _ = model(train_batch.index(idx), train_targets[idx])
            loss = F.cross_entropy(
                logits.flatten(0, 1), train_targets[idx].flatten(), ignore_index=IGNORE
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        if epoch % params.check_every and epoch != params.epochs:
            continue
        record = {
            "epoch": epoch,
            "train_or_node": or_node_accuracy(model, train_batch, train_targets),
            "val_or_node": or_node_accuracy(model, val_batch, val_targets),
            "val_sequence": evaluate(model, domain, val, decoder="aog", with_success=False)[
                "sequence_accuracy"
            ],
        }
        history.append(record)
        key = (record["val_or_node"], record["val_sequence"])
        if best is None or key > best[0]:
            best = (key, copy.deepcopy(model.state_dict()), epoch)
    assert best is not None  # epochs >= 1 always checks the last one
    model.load_state_dict(best[1])
    model.eval()
    return model, {"chosen_epoch": best[2], "history": history}


def run(params: OrNodeMLPParams, seed: int, extra: int, test: bool) -> dict[str, Any]:
    """The probe on seed `seed`'s splits: trained, chosen on val, scored once on test."""
    domain = load_household()
    rows = build_samples(seed, domain=domain)
    splits = ("train", "val", "test", "test_unseen")
    data = {name: [r.plan_sample() for r in rows[name]] for name in splits}
    train = data["train"] + [e.plan_sample() for e in extra_train(extra, seed, domain=domain)]
    started = time.process_time()
    with torch_threads(1):
        model, record = train_or_node_mlp(domain, train, data["val"], params, seed)
        out: dict[str, Any] = {
            "params": asdict(params),
            "seed": seed,
            "n_train": len(train),
            **record,
        }
        for split in ("test", "test_unseen") if test else ():
            metrics = evaluate(
                model, domain, data[split], decoder="aog", with_success=False, with_decisions=True
            )
            out[f"{split}_sequence"] = metrics["sequence_accuracy"]
            out[f"{split}_per_or_node"] = {
                k: {"accuracy": v["accuracy"], "reached": v["reached"]}
                for k, v in metrics["decision_errors"].items()
                if k != "(not a parse)"
            }
    out["cpu_seconds"] = time.process_time() - started
    return out


def summary(out: dict[str, Any]) -> str:
    chosen = next(h for h in out["history"] if h["epoch"] == out["chosen_epoch"])
    lines = [
        f"{out['n_train']} training samples, epoch {out['chosen_epoch']}: train or-node "
        f"{chosen['train_or_node']:.3f}, val or-node {chosen['val_or_node']:.3f}, val sequence "
        f"{chosen['val_sequence']:.3f}, {out['cpu_seconds']:.0f} s CPU"
    ]
    if "test_sequence" in out:
        lines.append(
            f"  test sequence {out['test_sequence']:.3f}, "
            f"test_unseen {out['test_unseen_sequence']:.3f}"
        )
        per = out["test_per_or_node"]
        lines.append(
            "  test (reached with every earlier decision right): "
            + "; ".join(
                f"{k} {v['accuracy']:.3f} n={v['reached']}"
                for k, v in sorted(per.items())
                if answer_in_input(k) or k == "Task"
            )
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    defaults = OrNodeMLPParams()
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--extra", type=int, default=0, help="oracle extra_train samples to add")
    parser.add_argument("--noise", type=float, default=defaults.noise)
    parser.add_argument("--epochs", type=int, default=defaults.epochs)
    parser.add_argument("--hidden", type=int, default=defaults.hidden)
    parser.add_argument("--layers", type=int, default=defaults.layers)
    parser.add_argument("--test", action="store_true", help="score test too (for the record)")
    parser.add_argument("--json", type=Path, help="append the result to this JSON-lines file")
    args = parser.parse_args(argv)
    for name in ("epochs", "hidden", "layers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.noise < 0 or args.extra < 0:
        parser.error("--noise and --extra must be >= 0")
    params = OrNodeMLPParams(
        hidden=args.hidden, layers=args.layers, epochs=args.epochs, noise=args.noise
    )
    out = run(params, args.seed, args.extra, args.test)
    print(summary(out))
    if args.json:
        with args.json.open("a") as f:
            f.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
