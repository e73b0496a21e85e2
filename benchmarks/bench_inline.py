"""A lone POST /plan planned on the event loop against the same request handed to the forward
thread: two servers of this checkout side by side (`plan_inline_lone` true and false), taking
turns, on the same fresh scenes and the same models.

    .venv/bin/python benchmarks/bench_inline.py --checkpoints MODELS [--data DIR]
        [--decoder aog] [--rounds 30] [--per-turn 40] [--clients 8] [--seconds 5] [--seed 0]
        [--json OUT.json]

One client: the two servers alternate every `--per-turn` requests for `--rounds` rounds (the
order flips each round), so that the machine's load drifts onto both alike; server CPU per
request from /proc. `--clients N`: N closed-loop clients on each server in turn for
`--seconds` (twice each), p50 / p99 latency and server CPU per request, to show that a crowd
still shares forward passes. Also checks that both servers gave the same plans.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path
from typing import Any

from common import (
    Server,
    benchmark_data,
    find_checkpoints,
    load_average,
    log,
    machine,
    prepare_service,
    read_splits,
    scratch_dir,
    ten_object_bodies,
    write_json,
)

MODES = ("thread", "inline")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--checkpoints", type=Path, required=True, help="action_lstm.pt, aog_lstm.pt"
    )
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--seed", type=int, default=0, help="data and bodies")
    parser.add_argument("--decoder", choices=("constrained", "aog", "auto"), default="aog")
    parser.add_argument("--rounds", type=int, default=30, help="one-client rounds (<= 100)")
    parser.add_argument("--per-turn", type=int, default=40, help="requests a turn (<= 200)")
    parser.add_argument("--clients", type=int, default=8, help="the crowd (1..64; 0: none)")
    parser.add_argument("--seconds", type=float, default=5.0, help="a crowd's turn (<= 30)")
    parser.add_argument("--json", type=Path, help="write the results here")
    args = parser.parse_args(argv)
    if not 1 <= args.rounds <= 100 or not 1 <= args.per_turn <= 200:
        parser.error("--rounds must be 1..100 and --per-turn 1..200")
    if not 0 <= args.clients <= 64 or not 0.2 <= args.seconds <= 30:
        parser.error("--clients must be 0..64 and --seconds 0.2..30")
    return args


def _crowd(server: Server, key: str, bodies: list[dict], clients: int, seconds: float) -> dict:
    import httpx

    latencies: list[float] = []
    until = time.perf_counter() + seconds

    def client(first: int) -> None:
        with httpx.Client(headers={"Authorization": f"Bearer {key}"}, timeout=60) as http:
            i = first
            while time.perf_counter() < until:
                started = time.perf_counter()
                response = http.post(f"{server.url}/plan", json=bodies[i % len(bodies)])
                if response.status_code != 200:
                    raise SystemExit(f"{server.name}: POST /plan {response.status_code}")
                latencies.append(time.perf_counter() - started)
                i += clients

    threads = [threading.Thread(target=client, args=(i,)) for i in range(clients)]
    cpu = server.cpu_seconds()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    latencies.sort()
    return {
        "requests": len(latencies),
        "p50_ms": latencies[len(latencies) // 2] * 1000,
        "p99_ms": latencies[int(len(latencies) * 0.99)] * 1000,
        "cpu_ms_per_request": (server.cpu_seconds() - cpu) * 1000 / len(latencies),
    }


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import httpx

    from ml.checkpoint import load_checkpoint
    from ml.household import load_household

    log(f"bench_inline: seed {args.seed}, decoder {args.decoder}, {args.rounds} rounds")
    domain = load_household()
    results: dict[str, Any] = {
        "benchmark": "bench_inline",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "decoder": args.decoder,
        "machine": machine(),
    }
    models = {k: load_checkpoint(p, domain) for k, p in find_checkpoints(args.checkpoints).items()}
    with scratch_dir(False, "aogplan-bench-inline-") as scratch:
        data_dir = benchmark_data(args.seed, args.data, scratch)
        pool = read_splits(data_dir, domain, ("pool",))["pool"]
        turns = 2 * args.rounds * args.per_turn
        bodies = ten_object_bodies(domain, pool, 40 + turns, args.seed)
        for body in bodies:
            body["decoder"] = args.decoder
        servers, keys = {}, {}
        for mode in MODES:
            (scratch / mode).mkdir()
            keys[mode] = prepare_service(scratch / mode, models)
            env = {
                "AOGPLAN_PLAN_BATCHING": "true",
                "AOGPLAN_PLAN_REQUIRES_KEY": "true",
                "AOGPLAN_PLAN_INLINE_LONE": str(mode == "inline").lower(),
            }
            servers[mode] = Server(scratch / mode, env, mode)
        clients = {
            mode: httpx.Client(headers={"Authorization": f"Bearer {keys[mode]}"}, timeout=60)
            for mode in MODES
        }
        answers: dict[str, list[dict]] = {mode: [] for mode in MODES}
        cpu = dict.fromkeys(MODES, 0.0)
        try:
            for mode, server in servers.items():
                server.start(timeout=300)
                for body in bodies[:40]:  # warm-up
                    clients[mode].post(f"{server.url}/plan", json=body)
            # One client: every scene a new one (a service sees no scene twice), each asked of
            # both servers in the same turn order.
            for r in range(args.rounds):
                order = MODES if r % 2 == 0 else MODES[::-1]
                start = 40 + r * args.per_turn
                turn = bodies[start : start + args.per_turn]
                for mode in order:
                    server = servers[mode]
                    before = server.cpu_seconds()
                    for body in turn:
                        response = clients[mode].post(f"{server.url}/plan", json=body)
                        if response.status_code != 200:
                            raise SystemExit(f"{mode}: POST /plan {response.status_code}")
                        answers[mode].append(response.json())
                    cpu[mode] += server.cpu_seconds() - before
            n = args.rounds * args.per_turn
            results["one_client_cpu_ms_per_request"] = {m: cpu[m] * 1000 / n for m in MODES}
            results["load_after_one_client"] = load_average()
            results["crowd"] = []
            for _ in range(2 if args.clients else 0):
                for mode in MODES:
                    row = _crowd(servers[mode], keys[mode], bodies, args.clients, args.seconds)
                    results["crowd"].append({"mode": mode, **row, "load": load_average()})
        finally:
            for client in clients.values():
                client.close()
            for server in servers.values():
                server.stop()
    results["same_plans"] = answers["thread"] == answers["inline"]
    results["load_average_end"] = load_average()
    print(report(results, args.clients))
    write_json(args.json, results)
    return 0 if results["same_plans"] else 1


def report(results: dict, clients: int) -> str:
    one = results["one_client_cpu_ms_per_request"]
    lines = [
        f"machine: {results['machine']['nproc']} cores, load average at start "
        f"{results['machine']['load_average']}, at end {results['load_average_end']}; "
        f"seed {results['seed']}; decoder {results['decoder']}; "
        f"same plans: {results['same_plans']}",
        "",
        f"one client, server CPU ms per request: thread {one['thread']:.3f}, "
        f"inline {one['inline']:.3f} ({one['inline'] / one['thread']:.2f}x)",
    ]
    if results["crowd"]:
        lines += [
            "",
            f"| {clients} clients | requests | p50 ms | p99 ms | server CPU ms/request |",
            "|---|---:|---:|---:|---:|",
        ]
        for row in results["crowd"]:
            lines.append(
                f"| {row['mode']} | {row['requests']} | {row['p50_ms']:.1f} | "
                f"{row['p99_ms']:.1f} | {row['cpu_ms_per_request']:.2f} |"
            )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
