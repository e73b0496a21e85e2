"""A second machine: a server with an empty data directory on a trained installation's
database. How long it takes to be ready, whether it plans the same plans, and whether it
serves POST /plan as fast as the server whose data directory holds the checkpoints.

    .venv/bin/python benchmarks/bench_shared_store.py [--seconds 5] [--repeats 3]
        [--clients 8] [--seed 0] [--json OUT.json]

What it does: builds the benchmark data (no images; or `--data DIR`), trains the product's two
models for a few epochs (or takes `--checkpoints DIR`, or `--untrained` ones in the smoke
test: serving speed depends on the architecture, not the weights), registers them
through app.registry in a throwaway data folder (SQLite), then starts two `aogplan serve`
processes on that one database: `first` with the data folder that holds the checkpoints,
`second` with an empty one (it reads them from the shared store). Reported: each server's
time from start to `GET /readyz` 200, whether both answer the same plans for the same 10-object
bodies, and, `--repeats` times interleaved (so a change in the machine's load hits both
alike), POST /plan requests/s and p50/p99 with `--clients` clients for `--seconds` each.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from bench_serving import _models
from common import (
    Server,
    benchmark_data,
    load_average,
    log,
    machine,
    median,
    prepare_service,
    read_splits,
    scratch_dir,
    ten_object_bodies,
    write_json,
)
from load_tools import run_httpx

MAX_SECONDS = 60.0
MAX_CLIENTS = 64


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="data, bodies and quick models")
    parser.add_argument("--seconds", type=float, default=5.0, help=f"per run (<= {MAX_SECONDS})")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved runs per server")
    parser.add_argument("--clients", type=int, default=8, help=f"(<= {MAX_CLIENTS})")
    parser.add_argument("--bodies", type=int, default=200, help="distinct POST /plan bodies")
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--checkpoints", type=Path, help="folder with action_lstm.pt, aog_lstm.pt")
    parser.add_argument(
        "--untrained", action="store_true", help="untrained models (smoke tests only)"
    )
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    args = parser.parse_args(argv)
    if not 0 < args.seconds <= MAX_SECONDS:
        parser.error(f"--seconds must be in (0, {MAX_SECONDS}]")
    if not 1 <= args.clients <= MAX_CLIENTS or not 1 <= args.repeats <= 10:
        parser.error(f"--clients must be 1..{MAX_CLIENTS} and --repeats 1..10")
    return args


def timed_start(server: Server) -> float:
    started = time.perf_counter()
    server.start()
    return time.perf_counter() - started


def same_plans(first: Server, second: Server, key: str, bodies: list[dict]) -> bool:
    import httpx

    headers = {"Authorization": f"Bearer {key}"}
    for body in bodies:
        answers = [
            httpx.post(f"{s.url}/plan", json=body, headers=headers, timeout=60).json()
            for s in (first, second)
        ]
        if answers[0] != answers[1]:
            log(f"different answers for {body['task']}: {answers}")
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    from ml.household import load_household

    log(f"seed {args.seed}; load average before: {load_average()}")
    results: dict[str, Any] = {
        "benchmark": "bench_shared_store",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "machine": machine(),
        "load_before": load_average(),
    }
    domain = load_household()
    with scratch_dir(args.keep, "aogplan-shared-store-") as scratch:
        data = benchmark_data(args.seed, args.data, scratch)
        models, results["models"] = _models(args, domain, data)
        trained = scratch / "trained"
        key = prepare_service(trained, models)
        empty = scratch / "empty"
        empty.mkdir()
        database_url = f"sqlite:///{trained / 'aogplan.db'}"
        first = Server(trained, {"AOGPLAN_DATABASE_URL": database_url}, "first")
        second = Server(empty, {"AOGPLAN_DATABASE_URL": database_url}, "second")
        pool = read_splits(data, domain, ("pool",))["pool"]
        bodies = ten_object_bodies(domain, pool, args.bodies, args.seed)
        try:
            results["ready_s"] = {"first": timed_start(first), "second": timed_start(second)}
            log(f"ready after (s): {results['ready_s']}")
            results["same_plans"] = same_plans(first, second, key, bodies[:50])
            log(f"same plans on both: {results['same_plans']}")
            runs: dict[str, list[dict]] = {"first": [], "second": []}
            for repeat in range(args.repeats):
                order = (first, second) if repeat % 2 == 0 else (second, first)
                for server in order:
                    cpu = server.cpu_seconds()
                    run = run_httpx(
                        server.url, "POST", "/plan", key, bodies, args.clients, args.seconds
                    )
                    # CPU time per request: what a busy machine's other work changes least.
                    run["cpu_ms_per_request"] = (
                        (server.cpu_seconds() - cpu) * 1000 / max(run["requests"], 1)
                    )
                    runs[server.name].append(run)
                    log(
                        f"{server.name}: {run['rps']:.0f} req/s, p99 {run['p99_ms']:.1f} ms, "
                        f"{run['cpu_ms_per_request']:.2f} ms CPU per request"
                    )
        finally:
            first.stop()
            second.stop()
    summary = {
        name: {
            "rps": median([r["rps"] for r in values]),
            "p50_ms": median([r["p50_ms"] for r in values]),
            "p99_ms": median([r["p99_ms"] for r in values]),
            "cpu_ms_per_request": median([r["cpu_ms_per_request"] for r in values]),
            "errors": sum(r["errors"] for r in values),
        }
        for name, values in runs.items()
    }
    results["plan"] = summary
    results["runs"] = runs
    # Each repeat runs the two servers back to back: their ratio within a repeat is less
    # exposed to the load drifting than a ratio of medians.
    pairs = list(zip(runs["first"], runs["second"], strict=True))
    results["second_over_first_rps"] = median([b["rps"] / a["rps"] for a, b in pairs])
    results["second_over_first_cpu"] = median(
        [b["cpu_ms_per_request"] / a["cpu_ms_per_request"] for a, b in pairs]
    )
    results["load_after"] = load_average()
    log(
        f"POST /plan, second/first (median of paired runs): requests/s "
        f"{results['second_over_first_rps']:.3f}, CPU per request "
        f"{results['second_over_first_cpu']:.3f} (medians: first {summary['first']['rps']:.0f} "
        f"req/s, second {summary['second']['rps']:.0f})"
    )
    write_json(args.json, results)
    errors = summary["first"]["errors"] + summary["second"]["errors"]
    return 0 if results["same_plans"] and not errors else 1


if __name__ == "__main__":
    raise SystemExit(main())
