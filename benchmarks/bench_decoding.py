"""Planning cost in-process, without HTTP: CPU per plan of the step-by-step constrained decoder,
the one-pass decoder (ml/trie_decode.py) and the AOG-LSTM's parse, at several batch sizes, on
the 10-object POST /plan scenes of bench_serving.py. One torch thread, as the service plans.

    .venv/bin/python benchmarks/bench_decoding.py [--checkpoints DIR] [--seed 0]
        [--batches 1,8,64,128] [--plans 256] [--json OUT.json]

Each figure is process CPU time (not wall time: on a shared machine it depends less on the
others' load) over `--plans` plans in batches of the given size, the median of `--repeats`;
features are encoded inside the timed part, as the planner does. It also checks that the two
constrained decoders gave the same plans.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from common import (
    benchmark_data,
    find_checkpoints,
    load_average,
    log,
    machine,
    median,
    quick_models,
    read_splits,
    scratch_dir,
    ten_object_bodies,
    write_json,
)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", type=Path, help="folder with action_lstm.pt, aog_lstm.pt")
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--seed", type=int, default=0, help="data, scenes and quick models")
    parser.add_argument("--batches", default="1,8,64,128", help="batch sizes (each <= 1000)")
    parser.add_argument("--plans", type=int, default=256, help="plans per figure (<= 5000)")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (<= 10)")
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    try:
        args.batch_sizes = sorted({int(b) for b in args.batches.split(",") if b.strip()})
    except ValueError:
        parser.error(f"--batches {args.batches!r}: a comma-separated list of integers")
    if not args.batch_sizes or not all(1 <= b <= 1000 for b in args.batch_sizes):
        parser.error("--batches must be 1..1000")
    if not 1 <= args.plans <= 5000 or not 1 <= args.repeats <= 10:
        parser.error("--plans must be 1..5000 and --repeats 1..10")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch

    from ml.checkpoint import load_checkpoint
    from ml.domain.scene import Scene
    from ml.household import load_household
    from ml.planner import Planner

    torch.set_num_threads(1)
    log(f"bench_decoding: seed {args.seed}, batches {args.batch_sizes}, {args.plans} plans")
    domain = load_household()
    with scratch_dir(False, "aogplan-bench-decoding-") as scratch:
        data_dir = benchmark_data(args.seed, args.data, scratch)
        pool = read_splits(data_dir, domain, ("pool",))["pool"]
        if args.checkpoints is not None:
            paths = find_checkpoints(args.checkpoints)
            models: dict[str, Any] = {k: load_checkpoint(p, domain) for k, p in paths.items()}
        else:
            log("training quick models (the product configuration, a few epochs)")
            models = quick_models(domain, data_dir, args.seed)
    bodies = ten_object_bodies(domain, pool, args.plans, args.seed)
    items = [(b["task"], Scene.from_dict(b["scene"], domain.vocabulary)) for b in bodies]
    action, aog = models["action_lstm"].eval(), models["aog_lstm"].eval()
    planner = Planner(domain, action_model=action, aog_model=aog)
    # A request's scene is new to the service: no cache hit may flatter a figure.
    planner.scene_encoder.cache_size = 0

    def run(batch: int, decoder: str, one_pass: bool) -> tuple[float, list]:
        from ml import trie_decode

        # The planner takes the one-pass decoder up to MAX_STATES; -1 makes it step by step.
        limit = trie_decode.MAX_STATES
        trie_decode.MAX_STATES = limit if one_pass else -1
        try:
            plans = []
            started = time.process_time()
            for start in range(0, len(items), batch):
                plans += planner.plan_batch(items[start : start + batch], decoder=decoder)
            return (time.process_time() - started) * 1000 / len(items), plans
        finally:
            trie_decode.MAX_STATES = limit

    results: dict[str, Any] = {
        "benchmark": "bench_decoding",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "machine": machine(),
        "plans": len(items),
        "figures": {},
    }
    for batch in args.batch_sizes:
        row: dict[str, Any] = {}
        for name, decoder, one_pass in (
            ("step", "constrained", False),
            ("one_pass", "constrained", True),
            ("aog", "aog", True),
        ):
            run(batch, decoder, one_pass)  # warm-up
            timed = [run(batch, decoder, one_pass) for _ in range(args.repeats)]
            row[name] = median([t for t, _ in timed])
            row[f"{name}_plans"] = [r.plan for r in timed[0][1]]
        same = row.pop("step_plans") == row.pop("one_pass_plans")
        row.pop("aog_plans")
        row["same_plans"] = same
        results["figures"][str(batch)] = row
        log(
            f"batch {batch:4d}: step {row['step']:.3f}  one-pass {row['one_pass']:.3f}  "
            f"aog {row['aog']:.3f} ms CPU per plan; same plans: {same}"
        )
    results["load_average_end"] = load_average()
    print(report(results))
    write_json(args.json, results)
    return 0 if all(r["same_plans"] for r in results["figures"].values()) else 1


def report(results: dict) -> str:
    lines = [
        f"machine: {results['machine']['nproc']} cores, load average at start "
        f"{results['machine']['load_average']}, at end {results['load_average_end']}; "
        f"seed {results['seed']}; {results['plans']} plans per figure",
        "",
        "| batch | constrained, step by step | constrained, one pass | AOG-LSTM parse | "
        "one pass vs step | same plans |",
        "|---:|---:|---:|---:|---:|:---:|",
    ]
    for batch, r in results["figures"].items():
        lines.append(
            f"| {batch} | {r['step']:.3f} ms | {r['one_pass']:.3f} ms | {r['aog']:.3f} ms | "
            f"{r['step'] / r['one_pass']:.2f}x | {'yes' if r['same_plans'] else 'NO'} |"
        )
    lines.append("\n(CPU ms per plan, features and results included; one torch thread)")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
