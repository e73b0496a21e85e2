"""Two checkouts of the service side by side: POST /plan/batch and one POST /plan at a time,
each server's CPU per plan, in alternating rounds, on the same bodies and the same models.

    .venv/bin/python benchmarks/bench_checkouts.py --baseline DIR --checkpoints MODELS
        [--rounds 3] [--singles 100] [--decoder constrained] [--fresh] [--seed 0]
        [--json OUT.json]

`--baseline DIR` is another checkout of the repository (e.g. `git worktree add DIR COMMIT`,
or `git archive COMMIT | tar -x -C DIR`); this checkout is the other side. Each side migrates
its own data folder and registers the models of `--checkpoints` with its own code, then
serves from it (`aogplan serve` with PYTHONPATH=its checkout, one uvicorn worker, 127.0.0.1).
On a machine shared with other work the load moves from minute to minute: the two servers
take turns within each round, so a ratio of the two is what to read, not either figure
alone. Also checks that both sides gave the same plans (p to 1e-5).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from common import (
    ROOT,
    Server,
    benchmark_data,
    conditions,
    load_average,
    log,
    machine,
    median,
    post_batch,
    read_splits,
    scratch_dir,
    speed_gauge,
    ten_object_bodies,
    write_json,
)

BATCH_ITEMS = 1000
PREPARE = """
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1] + "/benchmarks")
from common import find_checkpoints, prepare_service
from ml.checkpoint import load_checkpoint
from ml.household import load_household
domain = load_household()
models = {k: load_checkpoint(p, domain) for k, p in find_checkpoints(Path(sys.argv[3])).items()}
print(prepare_service(Path(sys.argv[2]), models))
"""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", type=Path, required=True, help="the other checkout")
    parser.add_argument(
        "--checkpoints", type=Path, required=True, help="action_lstm.pt, aog_lstm.pt"
    )
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--seed", type=int, default=0, help="data and bodies")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds (<= 10)")
    parser.add_argument("--singles", type=int, default=100, help="POST /plan per round (<= 256)")
    parser.add_argument(
        "--decoder",
        choices=("constrained", "aog", "auto", "greedy"),
        default="constrained",
        help="what every POST /plan body asks for (as bench_serving.py --decoder)",
    )
    parser.add_argument(
        "--fresh",
        action="store_true",
        help="every request of every round a scene no server has seen (as a service sees "
        "them); default: the same 256 scenes in every round",
    )
    parser.add_argument(
        "--plan-workers",
        type=int,
        help="AOGPLAN_PLAN_WORKERS for both servers (default: theirs; a checkout from before "
        "planner processes ignores it)",
    )
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    if not (args.baseline / "app" / "main.py").is_file():
        parser.error(f"--baseline {args.baseline}: not a checkout of this repository")
    if not 1 <= args.rounds <= 10 or not 1 <= args.singles <= 256:
        parser.error("--rounds must be 1..10 and --singles 1..256")
    return args


def _prepare(checkout: Path, data_dir: Path, checkpoints: Path) -> str:
    """Migrate `data_dir` and register the models with `checkout`'s own code; its API key."""
    data_dir.mkdir()
    done = subprocess.run(
        [sys.executable, "-c", PREPARE, str(checkout), str(data_dir), str(checkpoints)],
        env={**os.environ, "PYTHONPATH": str(checkout)},
        cwd=checkout,  # `python -c` puts the working directory first on sys.path
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"{checkout}: preparing the service failed:\n{done.stderr[-2000:]}")
    return done.stdout.strip().splitlines()[-1]


def _singles(server: Server, key: str, bodies: list[dict]) -> tuple[list[dict], float]:
    import httpx

    out = []
    with httpx.Client(headers={"Authorization": f"Bearer {key}"}, timeout=60) as client:
        cpu = server.cpu_seconds()
        for body in bodies:
            response = client.post(f"{server.url}/plan", json=body)
            if response.status_code != 200:
                raise SystemExit(f"{server.name}: POST /plan {response.status_code}")
            out.append(response.json())
    return out, (server.cpu_seconds() - cpu) * 1000 / len(bodies)


def same_plans(a: list[dict], b: list[dict]) -> bool:
    for x, y in zip(a, b, strict=True):
        if [(s["action"], s["object"]) for s in x["plan"]] != [
            (s["action"], s["object"]) for s in y["plan"]
        ]:
            return False
        if any(abs(s["p"] - t["p"]) > 1e-5 for s, t in zip(x["plan"], y["plan"], strict=True)):
            return False
    return True


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from ml.household import load_household

    log(f"bench_checkouts: seed {args.seed}, baseline {args.baseline}, {args.rounds} rounds")
    domain = load_household()
    sides = {"baseline": args.baseline.resolve(), "this": ROOT}
    results: dict[str, Any] = {
        "benchmark": "bench_checkouts",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "decoder": args.decoder,
        "fresh": args.fresh,
        "machine": machine(),
        "sides": {name: str(path) for name, path in sides.items()},
        "rounds": [],
    }
    with scratch_dir(False, "aogplan-bench-checkouts-") as scratch:
        data_dir = benchmark_data(args.seed, args.data, scratch)
        pool = read_splits(data_dir, domain, ("pool",))["pool"]
        per_round = BATCH_ITEMS + args.singles
        n_bodies = 220 + args.rounds * per_round if args.fresh else 256
        bodies = ten_object_bodies(domain, pool, n_bodies, args.seed)
        for body in bodies:
            body["decoder"] = args.decoder
        requests = [bodies[i % len(bodies)] for i in range(BATCH_ITEMS)]

        def round_bodies(index: int) -> tuple[list[dict], list[dict]]:
            """The round's /plan/batch items and single requests."""
            if not args.fresh:
                return requests, bodies[: args.singles]
            start = 220 + index * per_round  # after the warm-up's
            return (
                bodies[start : start + BATCH_ITEMS],
                bodies[start + BATCH_ITEMS : start + per_round],
            )

        keys, servers = {}, {}
        env = {"AOGPLAN_PLAN_BATCHING": "true", "AOGPLAN_PLAN_REQUIRES_KEY": "true"}
        if args.plan_workers is not None:
            env["AOGPLAN_PLAN_WORKERS"] = str(args.plan_workers)
        for name, checkout in sides.items():
            keys[name] = _prepare(checkout, scratch / name, args.checkpoints)
            servers[name] = Server(scratch / name, {**env, "PYTHONPATH": str(checkout)}, name)
        try:
            for server in servers.values():
                try:
                    server.start(timeout=300)
                except SystemExit:
                    print(server.log_path.read_text()[-3000:], file=sys.stderr)
                    raise
                # Warm-up: a full batch starts the planner processes of a server that has
                # them; one more once they run warms them too.
                warm = [bodies[i % 220] for i in range(BATCH_ITEMS)]
                post_batch(server, keys[server.name], warm)
                results.setdefault("planner_processes", {})[server.name] = (
                    server.wait_planner_processes()
                )
                post_batch(server, keys[server.name], warm)
                _singles(server, keys[server.name], bodies[:20])
            answers: dict[str, Any] = {}
            for index in range(args.rounds):
                row: dict[str, Any] = {"load_average": load_average()}
                items, singles = round_bodies(index)
                for name, server in servers.items():
                    timing: dict[str, float] = {}
                    answers[name], seconds, cpu = post_batch(server, keys[name], items, timing)
                    row[f"{name}_batch_plans_per_s"] = BATCH_ITEMS / seconds
                    row[f"{name}_batch_plans_per_s_client_json"] = (
                        BATCH_ITEMS / timing["with_client_json"]
                    )
                    row[f"{name}_batch_cpu_ms_per_plan"] = cpu
                    # A new client for the request, as a script that keeps no connection sends
                    # it (and as the first six passes of docs/benchmarks.md timed it).
                    timing = {}
                    fresh = post_batch(server, keys[name], items, timing, fresh_client=True)
                    row[f"{name}_batch_plans_per_s_fresh_client"] = (
                        BATCH_ITEMS / timing["with_client_json"]
                    )
                    if fresh[0] != answers[name]:
                        raise SystemExit(f"{name}: the same batch answered otherwise")
                    answers[f"{name}_single"], cpu = _singles(server, keys[name], singles)
                    row[f"{name}_single_cpu_ms"] = cpu
                results["rounds"].append(row)
                log(" ".join(f"{k} {v:.3f}" for k, v in row.items() if k != "load_average"))
        finally:
            for server in servers.values():
                server.stop()
    results["same_plans"] = same_plans(answers["baseline"], answers["this"]) and same_plans(
        answers["baseline_single"], answers["this_single"]
    )
    results["load_average_end"] = load_average()
    results["speed_gauge_end_s"] = speed_gauge()
    print(report(results))
    write_json(args.json, results)
    return 0 if results["same_plans"] else 1


def report(results: dict) -> str:
    rounds = results["rounds"]

    def figure(key: str) -> float:
        return median([r[key] for r in rounds])

    def ratio(key: str) -> float:  # this / baseline, per round, then the median
        # A CPU figure reads 0 where a side used less than the clock's tick (10 ms, /proc) in
        # the round: no ratio there.
        pairs = [(r[f"this_{key}"], r[f"baseline_{key}"]) for r in rounds]
        return median([this / baseline for this, baseline in pairs if baseline > 0])

    lines = [
        f"machine: {results['machine']['nproc']} cores, {conditions(results)}; "
        f"seed {results['seed']}; {len(rounds)} rounds; same plans: {results['same_plans']}",
        "",
        "| figure | baseline | this checkout | this / baseline |",
        "|---|---:|---:|---:|",
    ]
    for key, label in (
        ("batch_plans_per_s", f"POST /plan/batch of {BATCH_ITEMS}, plans/s"),
        ("batch_plans_per_s_client_json", "the same with the client's JSON, plans/s"),
        (
            "batch_plans_per_s_fresh_client",
            "the same with a new client each (`httpx.post`), plans/s",
        ),
        ("batch_cpu_ms_per_plan", "POST /plan/batch, server CPU ms per plan"),
        ("single_cpu_ms", "one POST /plan at a time, server CPU ms per request"),
    ):
        lines.append(
            f"| {label} | {figure('baseline_' + key):.3f} | {figure('this_' + key):.3f} | "
            f"{ratio(key):.2f}x |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
