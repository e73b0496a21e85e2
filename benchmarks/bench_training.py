"""Training and generation speed: the full pipeline's wall time with the method's
accuracy checked, sample generation's samples/s, and seconds per Action-LSTM epoch.

    .venv/bin/python benchmarks/bench_training.py [--seed 0] [--repeats 3]
        [--pipeline-repeats 1] [--generation-items 10000] [--save DIR] [--json OUT.json]

What it does, on the benchmark of `ml.household.dataset.build_benchmark(seed)` (no images; or
`--data DIR`), with the product configuration ("ours" of ml/household/benchmark/run.py: the
AOG-LSTM schedule of `aogplan bench`, the Action-LSTM with the curriculum):
1. the full pipeline, through the method's API (what the service's jobs call): AOG-LSTM on the
   215 annotations -> generation on the 2,600-item pool -> Action-LSTM on annotated +
   generated plans with the curriculum, model selection on val; wall time per stage. Then the
   Action-LSTM is scored on test and test_unseen (constrained decoding: sequence accuracy,
   valid plans, success in the simulator) against the method issue's targets. `--save DIR`
   keeps the two models (action_lstm.pt, aog_lstm.pt) for `bench_serving.py --checkpoints`.
2. generation: `--generation-items` fresh pool items (scenes of the benchmark's generator for
   tasks 1-15, new ones every repeat, so no per-scene cache helps) labelled by that AOG-LSTM
   with `ml.generate.generate_samples`; samples/s, median of `--repeats`.
3. an Action-LSTM epoch on the training set (annotated + every generated sample; no
   validation inside the epochs timed): seconds per epoch, median of `--repeats` epochs.
`--quick` shortens every schedule (a smoke test; its figures mean nothing).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    benchmark_data,
    load_average,
    log,
    machine,
    median,
    read_splits,
    scratch_dir,
    write_json,
)

MAX_REPEATS = 10
MAX_ITEMS = 100_000
# The method's accuracy targets, checked on the timed pipeline's Action-LSTM: a fast pipeline
# that learns nothing is no result.
ACCURACY_TARGETS = {
    "test/sequence_accuracy": 0.95,
    "test_unseen/sequence_accuracy": 0.90,
    "test/valid_parse_rate": 1.0,
    "test/success_rate": 0.95,
}
SPEED_TARGETS = {"pipeline_seconds": 600.0, "generation_samples_per_s": 2000.0}


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--seed", type=int, default=0, help="data, training and pool items")
    parser.add_argument("--repeats", type=int, default=3, help="generation runs, timed epochs")
    parser.add_argument("--pipeline-repeats", type=int, default=1, help="full pipeline runs")
    parser.add_argument("--generation-items", type=int, default=10_000, help="pool items")
    parser.add_argument("--quick", action="store_true", help="tiny schedules (smoke test)")
    parser.add_argument("--save", type=Path, help="write action_lstm.pt and aog_lstm.pt here")
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    args = parser.parse_args(argv)
    if not 1 <= args.repeats <= MAX_REPEATS:
        parser.error(f"--repeats must be 1..{MAX_REPEATS}")
    if not 1 <= args.pipeline_repeats <= MAX_REPEATS:
        parser.error(f"--pipeline-repeats must be 1..{MAX_REPEATS}")
    if not 1 <= args.generation_items <= MAX_ITEMS:
        parser.error(f"--generation-items must be 1..{MAX_ITEMS}")
    if args.seed < 0:
        parser.error("--seed must be >= 0")
    return args


def configs(quick: bool) -> tuple[Any, Any]:
    """The product configuration's AOG-LSTM and Action-LSTM ("ours" of `aogplan bench`)."""
    from ml.household.benchmark.schedule import FULL, QUICK, action_config, aog_config

    schedule = QUICK if quick else FULL
    epochs = schedule.aog_epochs
    epochs = epochs["ours"] if isinstance(epochs, dict) else epochs  # per configuration
    return aog_config("ours", 2 if quick else epochs), action_config("ours", schedule)


def run_pipeline(domain: Any, data: dict[str, list[Any]], quick: bool, seed: int) -> dict:
    from ml.generate import generate_samples
    from ml.household.benchmark.schedule import to_annotated
    from ml.samples import PlanSample
    from ml.train.action_lstm import train_action_lstm
    from ml.train.aog_lstm import train_aog_lstm

    aog_config, action_config = configs(quick)
    stages: dict[str, float] = {}
    started = time.perf_counter()
    t0 = time.perf_counter()
    aog = train_aog_lstm(
        domain, to_annotated(domain, data["train"]), to_annotated(domain, data["val"]),
        aog_config, seed=seed,
    ).model  # fmt: skip
    stages["aog_lstm"] = time.perf_counter() - t0
    log(f"pipeline: AOG-LSTM {stages['aog_lstm']:.1f} s")
    t0 = time.perf_counter()
    generated = generate_samples(aog, domain, data["pool"])
    stages["generation"] = time.perf_counter() - t0
    log(f"pipeline: generation of {len(generated)} samples {stages['generation']:.1f} s")
    t0 = time.perf_counter()
    plans = [PlanSample(g.task, g.scene, g.plan, g.uncertainty) for g in generated]
    result = train_action_lstm(domain, data["train"], plans, data["val"], action_config, seed=seed)
    stages["action_lstm"] = time.perf_counter() - t0
    wall = time.perf_counter() - started
    log(f"pipeline: Action-LSTM {stages['action_lstm']:.1f} s; total {wall:.1f} s")
    history = result.history
    epoch_seconds = _epoch_seconds(history)
    return {
        "wall_seconds": wall,
        "stages": stages,
        "aog_config": aog_config.to_dict() if hasattr(aog_config, "to_dict") else str(aog_config),
        "action_config": action_config.to_dict(),
        "action_epochs": len(history),
        "action_epoch_seconds_median": median(epoch_seconds),
        "samples_per_epoch": [h["n_samples"] for h in history],
        "selected": {k: v for k, v in result.metrics.items() if not isinstance(v, dict)},
        "models": (result.model, aog),
        "generated": plans,
    }


def _epoch_seconds(history: list[dict]) -> list[float]:
    """Each epoch's duration from the history's cumulative `seconds`."""
    ends = [h["seconds"] for h in history]
    return [end - start for start, end in zip([0.0, *ends[:-1]], ends, strict=True)]


def score(domain: Any, model: Any, data: dict[str, list[Any]]) -> dict[str, Any]:
    from ml.metrics import evaluate

    out: dict[str, Any] = {}
    for split in ("test", "test_unseen"):
        metrics = evaluate(model, domain, data[split], decoder="constrained")
        for name in ("sequence_accuracy", "valid_parse_rate", "success_rate"):
            out[f"{split}/{name}"] = metrics.get(name)
    out["targets_met"] = {
        name: out.get(name) is not None and out[name] >= target
        for name, target in ACCURACY_TARGETS.items()
    }
    return out


def fresh_pool(domain: Any, n: int, seed: int) -> list[Any]:
    """`n` (task, scene) pool items over every task, from the benchmark's scene generator
    (about 15% infeasible, as the pool is), with their own seed stream."""
    from ml.household.generator import generate
    from ml.samples import PoolItem

    rng = np.random.default_rng([seed, 7])
    tasks = list(domain.tasks.values())
    items = []
    for i in range(n):
        task = tasks[i % len(tasks)]
        scene, _ = generate(task, rng, feasible=bool(rng.random() >= 0.15))
        items.append(PoolItem(task.name, scene, sample_id=f"gen-{seed}-{i}"))
    return items


def time_generation(domain: Any, aog: Any, n: int, repeats: int, seed: int) -> dict:
    import torch

    from ml.generate import generate_samples

    generate_samples(aog, domain, fresh_pool(domain, min(n, 500), seed + 1000))  # warm-up
    runs = []
    for repeat in range(repeats):
        items = fresh_pool(domain, n, seed + repeat)
        started = time.perf_counter()
        samples = generate_samples(aog, domain, items)
        seconds = time.perf_counter() - started
        runs.append({"seconds": seconds, "samples_per_s": len(samples) / seconds})
        log(f"generation {repeat + 1}/{repeats}: {len(samples) / seconds:.0f} samples/s")
    return {
        "items": n,
        "samples_per_s": median([r["samples_per_s"] for r in runs]),
        "threads": 1,  # generate_samples' default (ml/generate.py says why)
        "process_threads": torch.get_num_threads(),
        "runs": runs,
    }


def time_epochs(domain: Any, data: dict, generated: list, repeats: int, quick: bool) -> dict:
    from ml.train.action_lstm import train_action_lstm

    _, config = configs(quick)
    # Every sample in every epoch (the curriculum would admit fewer early on) and no
    # validation: what is timed is the epoch itself.
    config = config.replace(epochs=repeats, curriculum=False, eval_every=repeats + 1)
    result = train_action_lstm(domain, data["train"], generated, [], config, seed=0)
    history = result.history
    seconds = _epoch_seconds(history)
    for i, s in enumerate(seconds):
        log(f"Action-LSTM epoch {i + 1}/{repeats}: {s:.2f} s ({history[i]['n_samples']} samples)")
    return {
        "samples": history[0]["n_samples"],
        "seconds_per_epoch": median(seconds),
        "epochs": seconds,
        "threads": result.metrics.get("threads"),
        "batch_size": config.training.batch_size,
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # unwind: the scratch folder goes
    from ml.checkpoint import save_checkpoint
    from ml.household import load_household

    started = time.perf_counter()
    results: dict[str, Any] = {
        "benchmark": "bench_training",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "quick": args.quick,
        "machine": machine(),
    }
    log(f"bench_training: seed {args.seed}{' (quick)' if args.quick else ''}")
    domain = load_household()
    with scratch_dir(args.keep, "aogplan-bench-training-") as scratch:
        data_dir = benchmark_data(args.seed, args.data, scratch)
        rows = read_splits(data_dir, domain, ("train", "val", "pool", "test", "test_unseen"))
    data: dict[str, list[Any]] = {
        name: [r.plan_sample() for r in rows[name]]
        for name in ("train", "val", "test", "test_unseen")
    }
    data["pool"] = [r.pool_item() for r in rows["pool"]]
    if args.quick:
        data = {k: v[: max(20, len(v) // 10)] for k, v in data.items()}
    results["data"] = {k: len(v) for k, v in data.items()}

    pipelines = []
    for repeat in range(args.pipeline_repeats):
        log(f"pipeline run {repeat + 1}/{args.pipeline_repeats}")
        pipelines.append(run_pipeline(domain, data, args.quick, args.seed))
    action, aog = pipelines[-1]["models"]
    generated = pipelines[-1]["generated"]
    results["accuracy"] = score(domain, action, data)
    log(f"accuracy: {results['accuracy']}")
    results["pipeline"] = {
        "wall_seconds": median([p["wall_seconds"] for p in pipelines]),
        "runs": [
            {k: v for k, v in p.items() if k not in ("models", "generated")} for p in pipelines
        ],
    }
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        for kind, model in (("action_lstm", action), ("aog_lstm", aog)):
            save_checkpoint(args.save / f"{kind}.pt", model, domain=domain, step=0, metrics={})
        log(f"saved the pipeline's models in {args.save}")

    results["generation"] = time_generation(
        domain, aog, args.generation_items, args.repeats, args.seed
    )
    results["action_epoch"] = time_epochs(domain, data, generated, args.repeats, args.quick)
    results["load_average_end"] = load_average()
    results["wall_seconds"] = round(time.perf_counter() - started, 1)
    print(report(results))
    write_json(args.json, results)
    return 0


def report(results: dict) -> str:
    pipeline, generation, epoch = (
        results["pipeline"],
        results["generation"],
        results["action_epoch"],
    )
    run = pipeline["runs"][-1]
    accuracy = results["accuracy"]
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in run["stages"].items())
    lines = [
        f"machine: {results['machine']['nproc']} cores ({results['machine']['cpu']}), "
        f"load average at start {results['machine']['load_average']}, "
        f"at end {results['load_average_end']}",
        "",
        "| figure | value | target |",
        "|---|---:|---:|",
        f"| full pipeline wall time (median of {len(pipeline['runs'])}) | "
        f"{pipeline['wall_seconds']:.0f} s | <= {SPEED_TARGETS['pipeline_seconds']:.0f} s |",
        f"| generation, {generation['items']} pool samples (median of {len(generation['runs'])}) | "
        f"{generation['samples_per_s']:.0f} samples/s | "
        f">= {SPEED_TARGETS['generation_samples_per_s']:.0f} |",
        f"| Action-LSTM epoch, {epoch['samples']} samples (median of {len(epoch['epochs'])}) | "
        f"{epoch['seconds_per_epoch']:.2f} s | |",
    ]
    for name, target in ACCURACY_TARGETS.items():
        value = accuracy.get(name)
        shown = "n/a" if value is None else f"{value:.3f}"
        lines.append(f"| {name} (constrained) | {shown} | >= {target} |")
    lines += [
        "",
        f"pipeline stages: {stages}; Action-LSTM {run['action_epochs']} epochs, "
        f"median {run['action_epoch_seconds_median']:.2f} s each (validation included)",
        f"threads: training {epoch['threads']}, generation {generation['threads']} "
        f"(torch default in this process: {results['machine']['torch_threads_default']})",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
