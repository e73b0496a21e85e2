"""Load test: robots on POST /plan and people on the labeling API at once, while a training
job runs in the service's worker. Bounded in clients, time and requests; loopback only.

    .venv/bin/python benchmarks/load_plan.py --clients 8 --seconds 30 [--seed 0] [--record]

What it does: builds a throwaway data directory (the household domain, seeded annotated
scenes), starts `aogplan serve` on 127.0.0.1 with its in-process worker, trains a first small
Action-LSTM through the API (so /plan has a model), starts a longer training job, then runs
half the clients on POST /plan (an API key of scope `plan`) and half on labeling (an API key of
scope `api`: read a scene, save its objects with the version read, save its annotation), each
on its own scene. It reports p50/p99 latency per request kind, errors (any non-2xx), and
every "database is locked" seen in a response or the server's log. `--record` appends the
result to docs/benchmarks.md. Exit status 1 when there was any error.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import os
import platform
import random
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MAX_CLIENTS = 64
MAX_SECONDS = 300
MAX_REQUESTS = 200_000
LOCKED = "database is locked"
LOAD_BEFORE = 0.0


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--clients", type=int, default=8, help=f"concurrent clients (<= {MAX_CLIENTS})"
    )
    parser.add_argument(
        "--seconds", type=float, default=30, help=f"load duration (<= {MAX_SECONDS})"
    )
    parser.add_argument("--max-requests", type=int, default=50_000, help="stop after this many")
    parser.add_argument("--seed", type=int, default=0, help="scenes, plans and client order")
    parser.add_argument("--scenes-per-task", type=int, default=6, help="annotated train scenes")
    parser.add_argument("--train-epochs", type=int, default=400, help="the background job's epochs")
    parser.add_argument("--record", action="store_true", help="append to docs/benchmarks.md")
    parser.add_argument("--keep", action="store_true", help="keep the data directory")
    args = parser.parse_args(argv)
    if not 2 <= args.clients <= MAX_CLIENTS:
        parser.error(f"--clients must be 2..{MAX_CLIENTS}")
    if not 1 <= args.seconds <= MAX_SECONDS:
        parser.error(f"--seconds must be 1..{MAX_SECONDS}")
    if not 1 <= args.max_requests <= MAX_REQUESTS:
        parser.error(f"--max-requests must be 1..{MAX_REQUESTS}")
    return args


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def prepare(data_dir: Path, seed: int, per_task: int) -> dict[str, Any]:
    """Migrate, install the domain, seed annotated scenes and make two API keys."""
    sys.path.insert(0, str(ROOT))
    from app.config import Settings
    from app.db import get_database, upgrade
    from app.security.accounts import create_api_key
    from app.storage.annotations import save_annotation
    from app.storage.domain import current_domain, install_domain
    from app.storage.scenes import create_scene
    from ml.household import load_household
    from ml.household.generator import generate

    settings = Settings(environment="test", data_dir=data_dir)
    database = get_database(settings)
    upgrade(database)
    rng = np.random.default_rng(seed)
    scenes: list[dict[str, Any]] = []
    with database.transaction() as session:
        install_domain(session, load_household())
        domain = current_domain(session)
        seen = (
            [t.name for t in domain.tasks.values() if t.seen]
            if isinstance(domain.tasks, dict)
            else [t.name for t in domain.tasks if t.seen]
        )
        for task in seen:
            for i in range(per_task + 2):
                split = "train" if i < per_task else "val"
                scene_ml, label = generate(domain.task(task), rng, feasible=True)
                data = scene_ml.to_dict()
                row = create_scene(
                    session,
                    domain,
                    objects=data["objects"],
                    agent=data["agent"],
                    split=split,
                    task=task,
                )
                save_annotation(
                    session,
                    scene_id=row.id,
                    task=task,
                    choices=list(label.choices),
                    annotator="bench",
                )
                scenes.append(
                    {"id": row.id, "task": task, "scene": data, "choices": list(label.choices)}
                )
        _, plan_key = create_api_key(session, "plan", "load test robots")
        _, api_key = create_api_key(session, "api", "load test labelers")
    database.dispose()
    return {"scenes": scenes, "plan_key": plan_key, "api_key": api_key}


def start_server(data_dir: Path, port: int, log_path: Path) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_")}
    env.update(
        AOGPLAN_DATA_DIR=str(data_dir),
        AOGPLAN_ENVIRONMENT="test",
        AOGPLAN_WORKER_IN_PROCESS="true",
        AOGPLAN_JOB_POLL_SECONDS="0.2",
        AOGPLAN_MODEL_POLL_SECONDS="1",
    )
    aogplan = Path(sys.executable).parent / "aogplan"
    log = log_path.open("w")
    # Loopback only: the load never leaves this machine.
    return subprocess.Popen(
        [
            str(aogplan),
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )


def wait_job(http: httpx.Client, job_id: int, timeout: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        response = http.get(f"/api/jobs/{job_id}")
        if response.status_code != 200:
            raise SystemExit(
                f"GET /api/jobs/{job_id}: {response.status_code} {response.text[:300]}"
            )
        job = response.json()
        if job["state"] in ("succeeded", "failed", "cancelled"):
            return job
        time.sleep(0.5)
    raise SystemExit(f"job {job_id} did not finish within {timeout:.0f}s")


class Recorder:
    def __init__(self) -> None:
        self.latencies: dict[str, list[float]] = {}
        self.errors: list[str] = []
        self.locked = 0
        self.conflicts = 0
        self.requests = 0

    def add(
        self, kind: str, started: float, response: httpx.Response | None, error: str = ""
    ) -> None:
        self.requests += 1
        self.latencies.setdefault(kind, []).append(time.perf_counter() - started)
        if response is not None and LOCKED in response.text:
            self.locked += 1
        if response is None or not 200 <= response.status_code < 300:
            what = error or f"{response.status_code} {response.text[:160]}"
            self.errors.append(f"{kind}: {what}")


async def plan_client(
    base: str,
    key: str,
    scenes: list[dict],
    rng: random.Random,
    rec: Recorder,
    until: float,
    cap: int,
) -> None:
    headers = {"Authorization": f"Bearer {key}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, timeout=60) as http:
        while time.monotonic() < until and rec.requests < cap:
            item = rng.choice(scenes)
            body = {"task": item["task"], "scene": item["scene"], "decoder": "constrained"}
            started = time.perf_counter()
            try:
                response = await http.post("/plan", json=body)
            except httpx.HTTPError as exc:
                rec.add("POST /plan", started, None, repr(exc))
                continue
            rec.add("POST /plan", started, response)


async def label_client(
    base: str, key: str, item: dict, rng: random.Random, rec: Recorder, until: float, cap: int
) -> None:
    headers = {"Authorization": f"Bearer {key}"}
    async with httpx.AsyncClient(base_url=base, headers=headers, timeout=60) as http:
        while time.monotonic() < until and rec.requests < cap:
            started = time.perf_counter()
            got = await http.get(f"/api/scenes/{item['id']}")
            rec.add("GET /api/scenes/{id}", started, got)
            if got.status_code != 200:
                continue
            scene = got.json()
            objects = scene["objects"]
            # Nudge one box a little, as dragging does; stays inside the image.
            target = objects[rng.randrange(len(objects))]
            x, y, w, h = target["bbox"]
            target["bbox"] = [min(max(x + rng.uniform(-0.005, 0.005), 0.0), 1.0 - w), y, w, h]
            started = time.perf_counter()
            saved = await http.patch(
                f"/api/scenes/{item['id']}", json={"version": scene["version"], "objects": objects}
            )
            rec.add("PATCH /api/scenes/{id}", started, saved)
            started = time.perf_counter()
            listed = await http.get("/api/annotations", params={"scene_id": item["id"]})
            rec.add("GET /api/annotations", started, listed)
            if listed.status_code != 200 or not listed.json()["data"]:
                continue
            annotation = listed.json()["data"][0]
            started = time.perf_counter()
            put = await http.put(
                f"/api/annotations/{annotation['id']}",
                json={
                    "version": annotation["version"],
                    "choices": item["choices"],
                    "comment": "load",
                },
            )
            rec.add("PUT /api/annotations/{id}", started, put)


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) * 1000


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    global LOAD_BEFORE
    LOAD_BEFORE = os.getloadavg()[0]
    print(f"load_plan: seed {args.seed}, {args.clients} clients, {args.seconds:.0f} s", flush=True)
    data_dir = Path(tempfile.mkdtemp(prefix="aogplan-load-"))
    log_path = data_dir / "server.log"
    server = None
    try:
        prepared = prepare(data_dir, args.seed, args.scenes_per_task)
        port = free_port()
        base = f"http://127.0.0.1:{port}"
        server = start_server(data_dir, port, log_path)
        api = {"Authorization": f"Bearer {prepared['api_key']}"}
        with httpx.Client(base_url=base, headers=api, timeout=60) as http:
            deadline = time.monotonic() + 120
            while True:
                try:
                    if http.get("/healthz").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline or server.poll() is not None:
                    raise SystemExit(f"the server did not start; see {log_path}")
                time.sleep(0.3)
            small = {"hidden": 64, "feature_hidden": 64, "epochs": 5, "eval_every": 5}
            first = http.post(
                "/api/jobs",
                json={"kind": "train_action_lstm", "params": {"config": small, "seed": args.seed}},
            )
            first.raise_for_status()
            done = wait_job(http, first.json()["id"], timeout=600)
            if done["state"] != "succeeded":
                raise SystemExit(f"the first training job {done['state']}: {done.get('error')}")
            time.sleep(1.5)  # the serving process picks the new model up (model_poll_seconds)
            long_config = {
                "hidden": 128,
                "feature_hidden": 128,
                "epochs": args.train_epochs,
                "eval_every": 10,
            }
            background = http.post(
                "/api/jobs",
                json={
                    "kind": "train_action_lstm",
                    "params": {"config": long_config, "seed": args.seed, "activate": False},
                    "allow_parallel": True,
                },
            )
            background.raise_for_status()
            job_id = background.json()["id"]
            while http.get(f"/api/jobs/{job_id}").json()["state"] == "queued":
                time.sleep(0.2)
        rec = Recorder()
        rng = random.Random(args.seed)
        scenes = prepared["scenes"]
        n_plan = args.clients // 2
        until = time.monotonic() + args.seconds

        async def run_all() -> None:
            tasks = [
                plan_client(
                    base,
                    prepared["plan_key"],
                    scenes,
                    random.Random(rng.random()),
                    rec,
                    until,
                    args.max_requests,
                )
                for _ in range(n_plan)
            ]
            tasks += [
                label_client(
                    base,
                    prepared["api_key"],
                    scenes[i % len(scenes)],
                    random.Random(rng.random()),
                    rec,
                    until,
                    args.max_requests,
                )
                for i in range(args.clients - n_plan)
            ]
            await asyncio.gather(*tasks)

        started = time.monotonic()
        asyncio.run(run_all())
        elapsed = time.monotonic() - started
        with httpx.Client(base_url=base, headers=api, timeout=60) as http:
            job = http.get(f"/api/jobs/{job_id}").json()
            http.post(f"/api/jobs/{job_id}/cancel")
        server_log = log_path.read_text(errors="replace")
        rec.locked += server_log.count(LOCKED)
        report = render(args, rec, elapsed, job)
        print(report)
        if args.record:
            append_record(report)
        return 1 if rec.errors or rec.locked else 0
    finally:
        if server is not None:
            server.terminate()
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                server.kill()
        if args.keep:
            print(f"data directory kept: {data_dir}")
        else:
            shutil.rmtree(data_dir, ignore_errors=True)


def render(args: argparse.Namespace, rec: Recorder, elapsed: float, job: dict[str, Any]) -> str:
    progress = job.get("progress") or {}
    lines = [
        f"### Load: {args.clients} clients for {elapsed:.0f} s while training ({dt.date.today()})",
        "",
        f"`benchmarks/load_plan.py --clients {args.clients} --seconds {args.seconds:.0f} "
        f"--seed {args.seed}` on {os.cpu_count()} CPUs ({platform.machine()}), SQLite, one "
        f"`aogplan serve` process with its in-process worker training an Action-LSTM "
        f"(job {job['state']}, epoch {progress.get('step', '?')}/{progress.get('total', '?')} "
        f"when the load ended). Machine load average before the run: {LOAD_BEFORE:.1f} "
        "(other work on the machine inflates the latencies).",
        "",
        "| request | count | p50 ms | p99 ms | req/s |",
        "|---|---|---|---|---|",
    ]
    for kind, values in sorted(rec.latencies.items()):
        p50, p99 = percentile(values, 50), percentile(values, 99)
        rate = len(values) / elapsed
        lines.append(f"| {kind} | {len(values)} | {p50:.1f} | {p99:.1f} | {rate:.1f} |")
    lines += [
        "",
        f'Errors (non-2xx): {len(rec.errors)}. "database is locked": {rec.locked}. '
        f"Requests: {rec.requests}.",
    ]
    if rec.errors:
        lines.append("First errors: " + "; ".join(rec.errors[:5]))
    return "\n".join(lines) + "\n"


def append_record(report: str) -> None:
    path = ROOT / "docs" / "benchmarks.md"
    if not path.exists():
        path.write_text("# Benchmarks\n\nRecorded results of the scripts in `benchmarks/`.\n")
    with path.open("a") as handle:
        handle.write("\n" + report)
    print(f"appended to {path}")


if __name__ == "__main__":
    sys.exit(main())
