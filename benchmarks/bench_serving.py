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
production server, `--repeats` + 1 times (the first is a warm-up). Reported: medians over the
repeats of requests/s, p50 and p99, server CPU per request (from /proc), the targets' ratios
(each taken per repeat between modes that ran back to back, then the median), and RSS.
"""

from __future__ import annotations

import argparse
import asyncio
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
    ten_object_bodies,
    write_json,
)

HERE = Path(__file__).resolve().parent
MAX_CLIENTS = 256
MAX_SECONDS = 60
MAX_REPEATS = 10
MAX_REQUESTS = 500_000  # per run, httpx client only (wrk is bounded by time)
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

# The targets, all on the production path (a key on every request).
TARGETS = {
    "validate_key_vs_demo": 0.9,  # POST /plan/validate at the most clients, key vs none
    "validate_vs_healthz": 0.4,  # the same with a key vs GET /healthz
    "plan_vs_validate": 0.6,  # POST /plan vs POST /plan/validate, both with a key
    "p99_ms_8": 15.0,  # POST /plan at 8 clients
    "cpu_ms_alone": 2.5,  # server CPU of one POST /plan at a time (1 client)
    "batch_plans_per_s": 10000.0,  # POST /plan/batch with 1,000 scenes
    "batched_vs_naive": 5.0,  # micro-batching vs one forward per request (naive mode)
}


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


# -- load generators ---------------------------------------------------------------------


def run_wrk(
    url: str, method: str, path: str, key: str, bodies: Path, clients: int, seconds: float
) -> dict:
    command = [
        "wrk",
        "-t1",  # one client thread: on a 2-core machine every other core serves
        f"-c{clients}",
        f"-d{max(1, round(seconds))}s",
        "--timeout",
        "30s",
        "-s",
        str(HERE / "plan_load.lua"),
        url,
        "--",
        path,
        key or "-",
        str(bodies),
        method,
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=seconds + 60)
    line = next((x for x in done.stdout.splitlines() if x.startswith("WRK_JSON ")), None)
    if done.returncode != 0 or line is None:
        raise SystemExit(f"wrk failed ({done.returncode}): {done.stdout[-2000:]}{done.stderr}")
    raw = json.loads(line.removeprefix("WRK_JSON "))
    errors = sum(raw[k] for k in ("connect", "read", "write", "status", "timeout"))
    seconds_run = raw["duration_us"] / 1e6
    return {
        "requests": raw["requests"],
        "errors": errors,
        "rps": raw["requests"] / seconds_run,
        "p50_ms": raw["p50_us"] / 1000,
        "p90_ms": raw["p90_us"] / 1000,
        "p99_ms": raw["p99_us"] / 1000,
        "max_ms": raw["max_us"] / 1000,
    }


def run_httpx(
    url: str, method: str, path: str, key: str, bodies: list[dict], clients: int, seconds: float
) -> dict:
    import httpx
    import numpy as np

    latencies: list[float] = []
    errors = 0
    encoded = [json.dumps(b).encode() for b in bodies]
    headers = {"Content-Type": "application/json"}
    if key:
        headers["Authorization"] = f"Bearer {key}"

    async def client(http: httpx.AsyncClient, offset: int, until: float) -> None:
        nonlocal errors
        i = offset
        while time.perf_counter() < until and len(latencies) < MAX_REQUESTS:
            i = (i + 1) % len(encoded)
            started = time.perf_counter()
            try:
                if method == "GET":
                    response = await http.get(path)
                else:
                    response = await http.post(path, content=encoded[i], headers=headers)
                ok = response.status_code == 200
            except httpx.HTTPError:
                ok = False
            latencies.append(time.perf_counter() - started)
            errors += not ok

    async def main() -> float:
        limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
        async with httpx.AsyncClient(base_url=url, limits=limits, timeout=30) as http:
            started = time.perf_counter()
            until = started + seconds
            await asyncio.gather(*(client(http, k * 17, until) for k in range(clients)))
            return time.perf_counter() - started

    elapsed = asyncio.run(main())
    ms = np.asarray(latencies) * 1000
    return {
        "requests": len(latencies),
        "errors": errors,
        "rps": len(latencies) / elapsed,
        "p50_ms": float(np.percentile(ms, 50)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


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


def run_batch(server: Server, key: str, bodies: list[dict], items: int) -> dict:
    requests = [bodies[i % len(bodies)] for i in range(items)]
    results, seconds, cpu_ms = post_batch(server, key, requests)
    bad = [r for r in results if "error" in r or not r.get("valid_parse")]
    if len(results) != items or bad:
        raise SystemExit(f"POST /plan/batch: {len(results)} results, {len(bad)} bad: {bad[:2]}")
    return {"seconds": seconds, "plans_per_s": items / seconds, "cpu_ms_per_plan": cpu_ms}


# -- the run -----------------------------------------------------------------------------


def summarize(runs: list[dict]) -> dict:
    return {
        "rps": median([r["rps"] for r in runs]),
        "p50_ms": median([r["p50_ms"] for r in runs]),
        "p99_ms": median([r["p99_ms"] for r in runs]),
        "cpu_ms_per_request": median([r["cpu_ms_per_request"] for r in runs]),
        "errors": sum(r["errors"] for r in runs),
        "requests": sum(r["requests"] for r in runs),
        "runs": runs,
    }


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
        bodies = ten_object_bodies(domain, pool, N_BODIES, args.seed)
        for body in bodies:
            body["decoder"] = args.decoder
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
            run_batch(batch, key, bodies, args.batch_items)  # warm-up
            batches = [run_batch(batch, key, bodies, args.batch_items) for _ in range(args.repeats)]
            results["plan_batch"] = {
                "items": args.batch_items,
                "plans_per_s": median([b["plans_per_s"] for b in batches]),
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
    results["wall_seconds"] = round(time.perf_counter() - started, 1)
    results["summary"] = _summary(results, args.client_counts)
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


def _summary(results: dict, client_counts: list[int]) -> dict:
    runs = results["runs"]
    top = max(client_counts)
    out: dict[str, Any] = {"clients_max": top}

    def paired(a: str, b: str) -> float | None:
        # Ratios per repeat (the two ran back to back), then the median.
        if a not in runs or b not in runs:
            return None
        pairs = zip(runs[a]["runs"], runs[b]["runs"], strict=True)
        return median([x["rps"] / y["rps"] for x, y in pairs])

    ratios = {
        "validate_key_vs_demo": paired(f"validate@{top}", f"validate_demo@{top}"),
        "validate_vs_healthz": paired(f"validate@{top}", f"healthz@{top}"),
        "plan_vs_validate": paired(f"plan@{top}", f"validate@{top}"),
        "plan_demo_vs_validate_demo": paired(f"plan_demo@{top}", f"validate_demo@{top}"),
        "batched_vs_naive": paired(f"plan@{top}", f"naive@{top}"),
    }
    out.update({name: value for name, value in ratios.items() if value is not None})
    if "plan@8" in runs:
        out["p99_ms_8"] = runs["plan@8"]["p99_ms"]
    if "plan@1" in runs:
        out["cpu_ms_alone"] = runs["plan@1"]["cpu_ms_per_request"]
    out["batch_plans_per_s"] = results["plan_batch"]["plans_per_s"]
    out["rss_mib"] = max(m["rss_mib"] for m in results["memory_end"].values())
    return out


NAMES = {
    "healthz": "GET /healthz",
    "validate_demo": "POST /plan/validate, no key (demo)",
    "validate": "POST /plan/validate, key (production)",
    "plan_demo": "POST /plan, no key (demo)",
    "plan": "POST /plan, key (production)",
    "naive": "POST /plan, key, one forward per request",
}


def report(results: dict) -> str:
    """The results as the markdown of docs/benchmarks.md."""
    runs, summary = results["runs"], results["summary"]
    lines = [
        f"machine: {results['machine']['nproc']} cores ({results['machine']['cpu']}), "
        f"load average at start {results['machine']['load_average']}, "
        f"at end {results['load_average_end']}; load tool {results['tool']}; "
        f"models: {results['models']['source']}; seed {results['seed']}",
        "",
        "| endpoint | clients | requests/s | p50 ms | p99 ms | server CPU ms/request | errors |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    order = list(NAMES)
    for key in sorted(runs, key=lambda k: (int(k.split("@")[1]), order.index(k.split("@")[0]))):
        name, clients = key.split("@")
        r = runs[key]
        lines.append(
            f"| {NAMES[name]} | {clients} | {r['rps']:.0f} | {r['p50_ms']:.1f} | "
            f"{r['p99_ms']:.1f} | {r['cpu_ms_per_request']:.2f} | {r['errors']} |"
        )
    batch = results["plan_batch"]
    lines += [
        "",
        f"POST /plan/batch, {batch['items']} scenes, key: {batch['plans_per_s']:.0f} plans/s, "
        f"server CPU {batch['cpu_ms_per_plan']:.3f} ms/plan (median of {len(batch['runs'])})",
        "",
        "| target | measured | met |",
        "|---|---:|:---:|",
    ]
    top = summary["clients_max"]
    rows = [
        ("validate_key_vs_demo", f"POST /plan/validate@{top} with a key vs without", ">=", "x"),
        ("validate_vs_healthz", f"POST /plan/validate@{top} with a key vs GET /healthz", ">=", "x"),
        ("plan_vs_validate", f"POST /plan@{top} vs POST /plan/validate@{top} (keys)", ">=", "x"),
        ("p99_ms_8", "p99 of POST /plan at 8 clients (key), ms", "<=", ""),
        ("cpu_ms_alone", "server CPU of one POST /plan alone (key), ms", "<=", ""),
        ("batch_plans_per_s", f"POST /plan/batch of {batch['items']}, plans/s", ">=", ""),
        ("batched_vs_naive", f"POST /plan@{top} micro-batched vs naive", ">=", "x"),
    ]
    for name, text, op, unit in rows:
        if name not in summary:
            continue
        value, target = summary[name], TARGETS[name]
        met = value >= target if op == ">=" else value <= target
        shown = f"{value:.2f}{unit}" if unit or value < 100 else f"{value:.0f}"
        lines.append(f"| {text} {op} {target:g}{unit} | {shown} | {'yes' if met else 'no'} |")
    if "plan_demo_vs_validate_demo" in summary:
        lines.append(
            f"\n- without a key (demo): POST /plan@{top} vs POST /plan/validate@{top}: "
            f"{summary['plan_demo_vs_validate_demo']:.2f}x"
        )
    for stage in ("memory_idle", "memory_warm", "memory_end"):
        mem = results[stage]
        lines.append(
            f"- RSS {stage.removeprefix('memory_')}: "
            + ", ".join(
                f"{n} {m['rss_mib']:.0f} MiB (peak {m['peak_rss_mib']:.0f})" for n, m in mem.items()
            )
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
