"""Serving speed: the production path (an API key on every /plan request) beside the demo
path (`AOGPLAN_PLAN_REQUIRES_KEY=false`, no key), with GET /healthz and POST /plan/validate as
floors, POST /plan/batch, and the service's memory. Loopback only; bounded in clients, time and
count.

    .venv/bin/python benchmarks/bench_serving.py [--checkpoints DIR] [--seconds 5]
        [--repeats 3] [--clients 1,8,64] [--modes ...] [--seed 0] [--json OUT.json]

What it does: builds the benchmark data (`ml.household.dataset.build_benchmark(seed)`, no
images; or `--data DIR`), turns pool scenes into 10-object POST /plan bodies, registers an
AOG-LSTM and an Action-LSTM through app.registry in a throwaway data folder (the models of
`--checkpoints DIR`, e.g. what `bench_training.py --save DIR` wrote; else a few epochs of the
product configuration, since serving speed depends on the architecture, not the weights) and
starts `aogplan serve` processes (one uvicorn worker each, 127.0.0.1, free ports, no job
worker) on that folder: "production" (the defaults: /plan needs a key), "demo" (no key
needed) and, with the `naive` mode, one with `AOGPLAN_PLAN_BATCHING=false`.

Modes (`--modes`, default all but naive): healthz (GET /healthz, production), validate (POST
/plan/validate with a `plan` key, production), validate_demo (the same without a key, demo),
plan (POST /plan with a key, production), plan_demo (without, demo), naive (with a key, no
micro-batching). `--repeats` times, interleaved so that a change in the machine's load hits
every mode alike: for each client count, each mode for `--seconds` with wrk (Debian's `wrk`,
if installed) or a bounded async httpx client. Then POST /plan/batch with 1,000 bodies on the
production server, `--repeats` + 2 times (the first two start and warm its planner
processes), each batch of bodies the server has not seen (none of the load's, none of another
batch's: pool scenes padded with distractors of their own), as a bulk client sends them.
Reported: medians over the repeats of requests/s, p50 and p99, server CPU per request (from
/proc), the targets' ratios (each taken per repeat between modes that ran back to back, then
the median), and RSS.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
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
    median,
    post_batch,
    prepare_service,
    quick_models,
    read_splits,
    scratch_dir,
    speed_gauge,
    ten_object_bodies,
    write_json,
)
from load_tools import run_httpx, run_wrk
from serving_report import report, summarize, summary

MAX_CLIENTS = 256
MAX_SECONDS = 60
MAX_REPEATS = 10
# mode -> (server, method, path, whether the request carries the API key)
MODES = {
    "healthz": ("production", "GET", "/healthz", False),
    "validate_demo": ("demo", "POST", "/plan/validate", False),
    "validate": ("production", "POST", "/plan/validate", True),
    "plan_demo": ("demo", "POST", "/plan", False),
    "plan": ("production", "POST", "/plan", True),
    "naive": ("naive", "POST", "/plan", True),
}
DEFAULT_MODES = "healthz,validate_demo,validate,plan_demo,plan"
N_BODIES = 256
BATCH_ITEMS = 1000


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoints", type=Path, help="folder with action_lstm.pt, aog_lstm.pt")
    parser.add_argument(
        "--untrained",
        action="store_true",
        help="serve untrained models of the product configuration (smoke tests only)",
    )
    parser.add_argument("--data", type=Path, help="benchmark folder (aogplan data build --out)")
    parser.add_argument("--seed", type=int, default=0, help="data, bodies and quick models")
    parser.add_argument("--seconds", type=float, default=5.0, help=f"per run (<= {MAX_SECONDS})")
    parser.add_argument(
        "--repeats", type=int, default=3, help=f"runs per figure (<= {MAX_REPEATS})"
    )
    parser.add_argument("--clients", default="1,8,64", help=f"client counts (<= {MAX_CLIENTS})")
    parser.add_argument(
        "--batch-items", type=int, default=BATCH_ITEMS, help="POST /plan/batch size"
    )
    parser.add_argument(
        "--modes",
        default=DEFAULT_MODES,
        help=f"what to load, of {', '.join(MODES)} (default: {DEFAULT_MODES})",
    )
    parser.add_argument("--tool", choices=("auto", "wrk", "httpx"), default="auto")
    parser.add_argument(
        "--server-env",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="extra environment for every server (e.g. OMP_NUM_THREADS=1); repeatable",
    )
    parser.add_argument(
        "--profile",
        type=Path,
        metavar="OUT.txt",
        help="also py-spy the production server under the largest client count (collapsed stacks)",
    )
    parser.add_argument(
        "--decoder",
        choices=("constrained", "aog", "auto", "greedy"),
        default="constrained",
        help="what every POST /plan body asks for (default constrained: the Action-LSTM; "
        "aog: the AOG-LSTM's parse, what `auto` serves when the teacher is better on val)",
    )
    parser.add_argument("--json", type=Path, help="write the results here")
    parser.add_argument("--keep", action="store_true", help="keep the scratch folder")
    args = parser.parse_args(argv)
    try:
        args.client_counts = sorted({int(c) for c in args.clients.split(",") if c.strip()})
    except ValueError:
        parser.error(f"--clients {args.clients!r}: a comma-separated list of integers")
    args.mode_list = [m for m in MODES if m in {x.strip() for x in args.modes.split(",")}]
    unknown = {x.strip() for x in args.modes.split(",")} - set(MODES)
    if unknown or not args.mode_list:
        parser.error(f"--modes {args.modes!r}: a comma-separated subset of {', '.join(MODES)}")
    if not args.client_counts or not all(1 <= c <= MAX_CLIENTS for c in args.client_counts):
        parser.error(f"--clients must be 1..{MAX_CLIENTS}")
    if not 0.5 <= args.seconds <= MAX_SECONDS:
        parser.error(f"--seconds must be 0.5..{MAX_SECONDS}")
    if not 1 <= args.repeats <= MAX_REPEATS:
        parser.error(f"--repeats must be 1..{MAX_REPEATS}")
    if not 1 <= args.batch_items <= BATCH_ITEMS:
        parser.error(f"--batch-items must be 1..{BATCH_ITEMS} (the service's default limit)")
    if args.checkpoints is not None and args.untrained:
        parser.error("--checkpoints and --untrained exclude each other")
    for item in args.server_env:
        if "=" not in item:
            parser.error(f"--server-env {item!r}: NAME=VALUE")
    if args.tool == "auto":
        args.tool = "wrk" if shutil.which("wrk") else "httpx"
    elif args.tool == "wrk" and not shutil.which("wrk"):
        parser.error("--tool wrk: wrk is not installed (apt-get install wrk)")
    return args


# -- checks ------------------------------------------------------------------------------


def check_server(server: Server, key: str, body: dict) -> None:
    """One request of each kind answers per the contract before any load is put on it; the
    production server refuses /plan without a key (so what is measured there is the key path)."""
    import httpx

    headers = {"Authorization": f"Bearer {key}"} if key else {}
    valid = httpx.post(f"{server.url}/plan/validate", json=body, headers=headers, timeout=30)
    if valid.status_code != 200 or valid.json() != {"valid": True}:
        raise SystemExit(f"{server.name}: POST /plan/validate {valid.status_code} {valid.text}")
    for decoder in ("constrained", "aog"):
        plan = httpx.post(
            f"{server.url}/plan", json={**body, "decoder": decoder}, headers=headers, timeout=60
        )
        if plan.status_code != 200 or not plan.json()["valid_parse"]:
            raise SystemExit(
                f"{server.name}: POST /plan ({decoder}) {plan.status_code} {plan.text}"
            )
    if key:
        anonymous = httpx.post(f"{server.url}/plan", json=body, timeout=30)
        if anonymous.status_code != 401:
            raise SystemExit(f"{server.name}: POST /plan without a key got {anonymous.status_code}")


def run_batch(server: Server, key: str, requests: tuple[list[dict], list[dict]]) -> dict:
    """The batch `requests[0]` on the kept-alive connection, `requests[1]` with a new client."""
    requests, again = requests
    items = len(requests)
    timing: dict[str, float] = {}
    results, seconds, cpu_ms = post_batch(server, key, requests, timing)
    bad = [r for r in results if "error" in r or not r.get("valid_parse")]
    if len(results) != items or bad:
        raise SystemExit(f"POST /plan/batch: {len(results)} results, {len(bad)} bad: {bad[:2]}")
    fresh: dict[str, float] = {}  # a new client each time (`httpx.post`), and its JSON
    post_batch(server, key, again, fresh, fresh_client=True)
    return {
        "seconds": seconds,
        "plans_per_s": items / seconds,
        "plans_per_s_with_client_json": items / timing["with_client_json"],
        "plans_per_s_fresh_client": items / fresh["with_client_json"],
        "cpu_ms_per_plan": cpu_ms,
    }


# -- the run -----------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    # A SIGTERM (a CI timeout, kill PID) unwinds like Ctrl-C, so the servers are stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    from ml.household import load_household

    started = time.perf_counter()
    results: dict[str, Any] = {
        "benchmark": "bench_serving",
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "seed": args.seed,
        "tool": args.tool,
        "machine": machine(),
        "settings": {
            "seconds": args.seconds,
            "repeats": args.repeats,
            "clients": args.client_counts,
            "server_env": args.server_env,
            "decoder": args.decoder,
        },
    }
    log(
        f"bench_serving: seed {args.seed}, {args.tool}, clients {args.client_counts}, "
        f"decoder {args.decoder}"
    )
    domain = load_household()
    with scratch_dir(args.keep, "aogplan-bench-serving-") as scratch:
        data_dir = benchmark_data(args.seed, args.data, scratch)
        pool = read_splits(data_dir, domain, ("pool",))["pool"]
        # The load's bodies, then POST /plan/batch's: past the load's, every request its own
        # (the new-client figure's too), as a bulk client sends scenes the server has not seen.
        n_batches = 2 * (args.repeats + 2)
        bodies = ten_object_bodies(domain, pool, N_BODIES + n_batches * args.batch_items, args.seed)
        for body in bodies:
            body["decoder"] = args.decoder
        bodies, fresh = bodies[:N_BODIES], bodies[N_BODIES:]
        size = args.batch_items
        slices = [fresh[i * size : (i + 1) * size] for i in range(n_batches)]
        batch_bodies = list(zip(slices[::2], slices[1::2], strict=True))
        bodies_file = scratch / "bodies.jsonl"
        bodies_file.write_text("".join(json.dumps(b, separators=(",", ":")) + "\n" for b in bodies))
        models, results["models"] = _models(args, domain, data_dir)
        service_dir = scratch / "service"
        service_dir.mkdir()
        key = prepare_service(service_dir, models)
        del models
        extra = dict(item.split("=", 1) for item in args.server_env)
        results["server_torch_threads"] = _torch_threads({**os.environ, **extra})
        # /plan/batch and the py-spy profile run on the production server.
        wanted = {MODES[m][0] for m in args.mode_list} | {"production"}
        server_env = {
            "production": {"AOGPLAN_PLAN_BATCHING": "true", "AOGPLAN_PLAN_REQUIRES_KEY": "true"},
            "demo": {"AOGPLAN_PLAN_BATCHING": "true", "AOGPLAN_PLAN_REQUIRES_KEY": "false"},
            "naive": {"AOGPLAN_PLAN_BATCHING": "false", "AOGPLAN_PLAN_REQUIRES_KEY": "true"},
        }
        servers = {
            name: Server(service_dir, {**extra, **env}, name)
            for name, env in server_env.items()
            if name in wanted
        }
        try:
            for server in servers.values():  # one after the other: they share the data folder
                server.start()
            results["memory_idle"] = {n: s.memory() for n, s in servers.items()}
            for name, server in servers.items():
                server_key = "" if name == "demo" else key
                check_server(server, server_key, bodies[0])
                warm = min(2, args.seconds)
                _load(args, server.url, "POST", "/plan", server_key, bodies_file, bodies, 8, warm)
            results["memory_warm"] = {n: s.memory() for n, s in servers.items()}
            log("servers ready and warm")
            results["runs"] = _measure(args, servers, key, bodies_file, bodies)
            batch = servers["production"]
            run_batch(batch, key, batch_bodies[0])  # warm-up: starts its planners
            results["planner_processes"] = batch.wait_planner_processes()
            run_batch(batch, key, batch_bodies[1])  # and warms them
            batches = [run_batch(batch, key, requests) for requests in batch_bodies[2:]]
            results["plan_batch"] = {
                "items": args.batch_items,
                "plans_per_s": median([b["plans_per_s"] for b in batches]),
                "plans_per_s_with_client_json": median(
                    [b["plans_per_s_with_client_json"] for b in batches]
                ),
                "plans_per_s_fresh_client": median(
                    [b["plans_per_s_fresh_client"] for b in batches]
                ),
                "cpu_ms_per_plan": median([b["cpu_ms_per_plan"] for b in batches]),
                "runs": batches,
            }
            log(f"POST /plan/batch: {results['plan_batch']['plans_per_s']:.0f} plans/s")
            results["memory_end"] = {n: s.memory() for n, s in servers.items()}
            if args.profile is not None:
                results["profile"] = _profile(args, servers["production"], key, bodies_file, bodies)
        finally:
            for server in servers.values():
                server.stop()
    results["load_average_end"] = load_average()
    results["speed_gauge_end_s"] = speed_gauge()
    results["wall_seconds"] = round(time.perf_counter() - started, 1)
    results["summary"] = summary(results, args.client_counts)
    print(report(results))
    write_json(args.json, results)
    errors = sum(v["errors"] for v in results["runs"].values())
    return 1 if errors else 0


def _torch_threads(env: dict[str, str]) -> int:
    """What torch.get_num_threads() is in a server process started with `env`."""
    code = "import torch; print(torch.get_num_threads())"
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    return int(done.stdout.strip())


def _models(args: argparse.Namespace, domain: Any, data_dir: Path) -> tuple[dict, dict]:
    from ml.checkpoint import load_checkpoint

    if args.checkpoints is not None:
        paths = find_checkpoints(args.checkpoints)
        models = {kind: load_checkpoint(path, domain) for kind, path in paths.items()}
        return models, {"source": "checkpoints", **{k: str(p) for k, p in paths.items()}}
    if args.untrained:
        from ml.household.benchmark.schedule import QUICK, action_config, aog_config
        from ml.models import build_model

        action = build_model("action_lstm_ours", action_config("ours", QUICK), domain)
        aog = build_model("aog_lstm_ours", aog_config("ours", 1), domain, seed=args.seed)
        return {"action_lstm": action.eval(), "aog_lstm": aog.eval()}, {"source": "untrained"}
    log("training quick models (the product configuration, a few epochs)")
    return quick_models(domain, data_dir, args.seed), {"source": "quick training"}


def _load(
    args: argparse.Namespace,
    url: str,
    method: str,
    path: str,
    key: str,
    bodies_file: Path,
    bodies: list[dict],
    clients: int,
    seconds: float,
) -> dict:
    if args.tool == "wrk":
        return run_wrk(url, method, path, key, bodies_file, clients, seconds)
    return run_httpx(url, method, path, key, bodies, clients, seconds)


def _measure(
    args: argparse.Namespace, servers: dict[str, Server], key: str, bodies_file: Path, bodies: list
) -> dict[str, dict]:
    runs: dict[str, list[dict]] = {}
    for repeat in range(args.repeats):
        for clients in args.client_counts:
            for name in args.mode_list:
                where, method, path, with_key = MODES[name]
                server = servers[where]
                cpu = server.cpu_seconds()
                run = _load(
                    args,
                    server.url,
                    method,
                    path,
                    key if with_key else "",
                    bodies_file,
                    bodies,
                    clients,
                    args.seconds,
                )
                run["cpu_ms_per_request"] = (
                    (server.cpu_seconds() - cpu) * 1000 / max(run["requests"], 1)
                )
                run["load_average"] = load_average()[0]
                runs.setdefault(f"{name}@{clients}", []).append(run)
                log(
                    f"repeat {repeat + 1}/{args.repeats} {name:13s} {clients:3d} clients: "
                    f"{run['rps']:7.0f} req/s  p50 {run['p50_ms']:6.1f} ms  "
                    f"p99 {run['p99_ms']:6.1f} ms  server CPU {run['cpu_ms_per_request']:.2f} "
                    f"ms/request  errors {run['errors']}"
                )
    return {name: summarize(r) for name, r in runs.items()}


def _profile(
    args: argparse.Namespace, server: Server, key: str, bodies_file: Path, bodies: list
) -> dict:
    """Where the production server's time goes under the largest client count (py-spy)."""
    from common import start_profile, summarize_profile

    assert server.process is not None
    clients = max(args.client_counts)
    args.profile.parent.mkdir(parents=True, exist_ok=True)
    spy = start_profile(server.process.pid, args.seconds, args.profile)
    time.sleep(0.5)  # py-spy attaches
    run = _load(args, server.url, "POST", "/plan", key, bodies_file, bodies, clients, args.seconds)
    _, err = spy.communicate(timeout=args.seconds + 60)
    if spy.returncode != 0 or not args.profile.exists():
        raise SystemExit(f"py-spy failed: {err.decode()[-1000:]}")
    top = summarize_profile(args.profile)
    log(f"profile of POST /plan at {clients} clients ({run['rps']:.0f} req/s): {args.profile}")
    for frame, own, inclusive in top:
        print(f"  {inclusive * 100:5.1f}% incl {own * 100:5.1f}% own  {frame}")
    return {"file": str(args.profile), "clients": clients, "run": run, "top": top}


if __name__ == "__main__":
    sys.exit(main())
