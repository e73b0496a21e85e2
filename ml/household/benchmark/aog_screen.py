"""Screening the paper AOG-LSTM alone: train it on the 215 annotations with some fields of
`AOGLSTMConfig.paper()` changed, and print its accuracy per or-node kind on val (and, once a
choice is made, on test) beside the paper MLP's.

    python -m ml.household.benchmark.aog_screen --set image_noise=0.2 --set epochs=100
    python -m ml.household.benchmark.aog_screen --test --mlp --json out.json

A run is about a minute: the same data (seed 0), training, selection and evidence as
`aogplan bench --only paper`'s first stage (ml.household.benchmark.run), without the rest of
the pipeline. Val is what to choose on; test is for the record. The per-or-node figures are
the decisions reached with every earlier one right (ml.metrics.decision_errors) and, for val,
also teacher-forced (the bench's per-epoch evidence).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from ml.household import load_household
from ml.household.benchmark.evidence import aog_training_record
from ml.household.benchmark.paper_config import answer_in_input
from ml.household.benchmark.schedule import FULL, action_config, to_annotated
from ml.household.dataset import build_samples, extra_train
from ml.metrics import evaluate
from ml.models.config import AOGLSTMConfig
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import aog_metrics, train_aog_lstm


def parse_value(text: str) -> Any:
    """`--set` values: JSON numbers and booleans, else the string itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def decisions(model: Any, domain: Any, samples: list[Any], decoder: str) -> dict[str, Any]:
    metrics = evaluate(model, domain, samples, decoder=decoder, with_decisions=True)
    return {
        "sequence_accuracy": metrics["sequence_accuracy"],
        "per_or_node": {
            k: v["accuracy"] for k, v in metrics["decision_errors"].items() if k != "(not a parse)"
        },
        "reached": {k: v["reached"] for k, v in metrics["decision_errors"].items()},
    }


def screen(
    overrides: dict[str, Any],
    seed: int,
    splits: tuple[str, ...],
    mlp: bool,
    model_seed: int | None = None,
    dev: int = 0,
) -> dict:
    """Train on data `seed` with model `model_seed` (default: the same); `dev` > 0 also
    scores teacher-forced on that many oracle `extra_train` samples of seed + 1, a set no
    bench stage uses (so choosing on it leaves val and test untouched)."""
    model_seed = seed if model_seed is None else model_seed
    domain = load_household()
    rows = build_samples(seed, domain=domain)
    data = {n: [r.plan_sample() for r in rows[n]] for n in ("train", "val", "test")}
    config = AOGLSTMConfig.paper(**overrides)
    annotated = to_annotated(domain, data["train"])
    started = time.process_time()
    result = train_aog_lstm(
        domain,
        annotated,
        to_annotated(domain, data["val"]),
        config,
        seed=model_seed,
        kind="aog_lstm",
    )
    record = aog_training_record(result, config, "aog_lstm", annotated)
    out: dict[str, Any] = {
        "overrides": overrides,
        "seed": seed,
        "model_seed": model_seed,
        "cpu_seconds": time.process_time() - started,
        "selected_epoch": result.metrics["selected_epochs"][0],
        "train_or_node": record["train"]["or_node_accuracy"],
        "val_or_node": result.metrics["or_node_accuracy"],
        "val_teacher_forced": record["val_per_or_node"],
        "history": [  # per epoch, without the per-or-node breakdowns
            {k: v for k, v in h.items() if not isinstance(v, dict)} for h in result.history
        ],
        "aog": {s: decisions(result.model, domain, data[s], "aog") for s in splits},
    }
    if dev:
        held = to_annotated(domain, [s.plan_sample() for s in extra_train(dev, seed + 1)])
        got = aog_metrics(result.model, held)
        out["dev"] = {k: got[k] for k in ("or_node_accuracy", "sequence_accuracy", "per_or_node")}
    if mlp:
        epochs = FULL.small_epochs["paper"]  # as Bench.baselines trains it
        small = action_config("paper", FULL, epochs=epochs, curriculum_k=epochs)
        model = train_action_lstm(
            domain, data["train"], [], data["val"], small, seed=model_seed, kind="mlp"
        ).model
        out["mlp"] = {s: decisions(model, domain, data[s], "greedy") for s in splits}
    return out


def summary(out: dict[str, Any]) -> str:
    lines = [
        f"{out['overrides']} (seed {out['seed']}, model seed {out['model_seed']}): "
        f"epoch {out['selected_epoch']}, train or-node "
        f"{out['train_or_node']:.3f}, val or-node {out['val_or_node']:.3f}, "
        f"{out['cpu_seconds']:.0f} s CPU"
    ]
    for split, got in out["aog"].items():
        mlp = (out.get("mlp") or {}).get(split, {}).get("per_or_node", {})
        kinds = sorted(k for k in got["per_or_node"] if answer_in_input(k))
        cells = [
            f"{k} {got['per_or_node'][k]:.3f}"
            + (f" (mlp {mlp[k]:.3f})" if k in mlp else "")
            + f" n={got['reached'][k]}"
            for k in kinds
        ]
        lines.append(f"  {split}: sequence {got['sequence_accuracy']:.3f}; " + "; ".join(cells))
    forced = out["val_teacher_forced"]
    cells = [f"{k} {v:.3f}" for k, v in sorted(forced.items()) if answer_in_input(k) or k == "Task"]
    lines.append("  val, teacher-forced: " + "; ".join(cells))
    if "dev" in out:
        dev = out["dev"]
        cells = [
            f"{k} {v:.3f}"
            for k, v in sorted(dev["per_or_node"].items())
            if k in ("EmptyCup", "Task")
        ]
        lines.append(
            f"  dev, teacher-forced: or-node {dev['or_node_accuracy']:.3f}, sequence "
            f"{dev['sequence_accuracy']:.3f}; " + "; ".join(cells)
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--seed", type=int, default=0, help="the data's seed")
    parser.add_argument("--model-seed", type=int, help="the model's seed (default: --seed)")
    parser.add_argument(
        "--dev", type=int, default=0, metavar="N", help="score N extra_train samples of seed+1"
    )
    parser.add_argument("--test", action="store_true", help="score test too (for the record)")
    parser.add_argument("--mlp", action="store_true", help="train the paper MLP to compare")
    parser.add_argument("--json", type=Path, help="append the result to this JSON-lines file")
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item!r}: expected FIELD=VALUE")
        overrides[name] = parse_value(value)
    try:
        AOGLSTMConfig.paper(**overrides)
    except ValueError as exc:
        parser.error(str(exc))
    splits = ("val", "test") if args.test else ("val",)
    out = screen(overrides, args.seed, splits, args.mlp, args.model_seed, args.dev)
    print(summary(out))
    if args.json:
        with args.json.open("a") as f:
            f.write(json.dumps(out) + "\n")


if __name__ == "__main__":
    main()
