"""The teaching loop through the product only: the demo, its pipeline, POST /plan on shifted
scenes, a simulated reviewer on the review queue over HTTP, the pipeline again.

1. a fresh data folder: `aogplan seed-demo`, then `aogplan jobs run pipeline --local`;
2. `aogplan serve` on the production path (an API key on every request);
3. POST /plan/batch, default settings (`decoder: "auto"`), on household scenes of a shifted
   distribution (`ml.household.dataset.shifted_test`: the agent never at its default spot but
   in the far half of the room, every box 35% larger; its own seed), scored against the
   household oracle: sequence accuracy on seen and unseen tasks, feasibility errors, and
   which decoder answered;
4. the first `--reviews` samples of GET /api/samples in its default order, each answered by a
   reviewer that always knows the right parse (the oracle) through
   POST /api/samples/{id}/review: accept when the generated parse is right, else correct;
   the recall of the pool's wrong generated labels among them;
5. `aogplan jobs run pipeline --local` again (what "retrain with my reviews" runs), then 3.

    .venv/bin/python benchmarks/bench_product_loop.py [--reviews 100] [--per-task 60]
        [--scene-seed 7] [--json out.json] [--keep | --data-dir DIR]

Everything a robot or a reviewer sees goes through HTTP; the oracle reads the scenes the
service returns. Several minutes on 2 cores (two pipelines); the results say the load.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import Server, load_average, log, machine, post_batch, scratch_dir  # noqa: E402

from ml.domain.scene import Scene  # noqa: E402
from ml.household import load_household  # noqa: E402
from ml.household.dataset import shifted_test  # noqa: E402
from ml.household.oracle import annotate  # noqa: E402

PAGE = 200  # GET /api/samples pages


def aogplan(data_dir: Path, *args: str) -> str:
    """Run the CLI on `data_dir`; its stdout. SystemExit with its output when it fails."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_")}
    env["AOGPLAN_DATA_DIR"] = str(data_dir)
    command = [str(Path(sys.executable).parent / "aogplan"), *args]
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    if done.returncode != 0:
        output = done.stdout[-2000:] + done.stderr[-3000:]
        raise SystemExit(f"aogplan {' '.join(args)} failed:\n{output}")
    return done.stdout


def api_key(data_dir: Path) -> str:
    out = aogplan(data_dir, "keys", "create", "--scope", "api", "--name", "product loop bench")
    for token in out.split():
        if token.startswith("aog_"):
            return token
    raise SystemExit(f"no key in the output of aogplan keys create:\n{out}")


def plan_scores(server: Server, key: str, samples: list[Any], domain: Any) -> dict[str, Any]:
    """POST /plan/batch (default settings) on `samples`: accuracy and feasibility errors."""
    bodies = [{"task": s.task, "scene": s.scene.to_dict()} for s in samples]
    results: list[dict] = []
    for start in range(0, len(bodies), 1000):
        chunk, _, _ = post_batch(server, key, bodies[start : start + 1000])
        results += chunk
    out: dict[str, Any] = {}
    for name, seen in (("seen", True), ("unseen", False)):
        right = wrong_feasibility = n = 0
        decoders: dict[str, int] = {}
        for sample, result in zip(samples, results, strict=True):
            if domain.task(sample.task).seen != seen:
                continue
            if "error" in result:
                raise SystemExit(f"POST /plan/batch refused an item: {result}")
            n += 1
            plan = tuple(f"{step['action']}({step['object']})" for step in result["plan"])
            truth = tuple(str(a) for a in sample.plan)
            right += plan == truth
            truth_feasible = truth != ("task_fail(task_fail)",)
            wrong_feasibility += bool(result["feasible"]) != truth_feasible
            decoder = result["decoder"]
            decoders[decoder] = decoders.get(decoder, 0) + 1
        out[name] = {
            "accuracy": right / max(n, 1),
            "feasibility_errors": wrong_feasibility,
            "n": n,
            "decoders": decoders,
        }
    return out


def pending_samples(client: httpx.Client) -> list[dict]:
    """Every pending sample, in the queue's default order."""
    out: list[dict] = []
    while True:
        page = client.get(
            "/api/samples", params={"review_state": "pending", "limit": PAGE, "offset": len(out)}
        )
        page.raise_for_status()
        data = page.json()["data"]
        out += data
        if len(data) < PAGE:
            return out


def oracle_choices(client: httpx.Client, domain: Any, sample: dict) -> tuple[int, ...]:
    scene = client.get(f"/api/scenes/{sample['scene_id']}")
    scene.raise_for_status()
    body = scene.json()
    ml_scene = Scene.from_dict(
        {"objects": body["objects"], "agent": body["agent"]}, domain.vocabulary
    )
    return tuple(annotate(domain.task(sample["task"]), ml_scene).choices)


def review(client: httpx.Client, domain: Any, n: int) -> dict[str, Any]:
    """The simulated reviewer on the first `n` of the queue; the recall of wrong labels."""
    queue = pending_samples(client)
    wrong = set()
    truth = {}
    for sample in queue:
        truth[sample["id"]] = oracle_choices(client, domain, sample)
        if tuple(sample["choices"]) != truth[sample["id"]]:
            wrong.add(sample["id"])
    picked = queue[:n]
    corrected = 0
    for sample in picked:
        right = truth[sample["id"]]
        body: dict[str, Any] = {"action": "accept", "version": sample["version"]}
        if tuple(sample["choices"]) != right:
            body = {"action": "correct", "choices": list(right), "version": sample["version"]}
            corrected += 1
        answer = client.post(f"/api/samples/{sample['id']}/review", json=body)
        if answer.status_code != 200:
            raise SystemExit(f"review of sample {sample['id']}: {answer.status_code} {answer.text}")
    found = sum(s["id"] in wrong for s in picked)
    return {
        "pool": len(queue),
        "wrong_in_pool": len(wrong),
        "reviewed": len(picked),
        "corrected": corrected,
        "recall": found / max(len(wrong), 1),
        "reasons_of_first": [s.get("reasons", []) for s in picked[:5]],
    }


def run(args: argparse.Namespace, data_dir: Path) -> dict[str, Any]:
    domain = load_household()
    scenes = shifted_test(args.per_task, args.scene_seed)
    timings: dict[str, float] = {}
    if args.data_dir is None:
        started = time.perf_counter()
        log("seeding the demo data")
        aogplan(data_dir, "seed-demo")
        timings["seed_demo_s"] = time.perf_counter() - started
        mark = time.perf_counter()
        log("pipeline (before any review)")
        aogplan(data_dir, "jobs", "run", "pipeline", "--local")
        timings["pipeline_before_s"] = time.perf_counter() - mark
    key = api_key(data_dir)
    server = Server(data_dir, {"AOGPLAN_PLAN_REQUIRES_KEY": "true"}, "product")
    # Production settings; the model poll quick, so that the retrained models are served soon.
    server.env.update(
        AOGPLAN_ENVIRONMENT="production",
        AOGPLAN_SECRET_KEY=secrets.token_urlsafe(48),
        AOGPLAN_MODEL_POLL_SECONDS="1",
    )
    server.start()
    try:
        client = httpx.Client(
            base_url=server.url, headers={"Authorization": f"Bearer {key}"}, timeout=120
        )
        before = plan_scores(server, key, scenes, domain)
        log(f"before: {json.dumps(before)}")
        mark = time.perf_counter()
        reviewed = review(client, domain, args.reviews)
        timings["review_s"] = time.perf_counter() - mark
        log(f"reviewed: {json.dumps(reviewed)}")
        mark = time.perf_counter()
        log("pipeline (after the reviews)")
        aogplan(data_dir, "jobs", "run", "pipeline", "--local")
        timings["pipeline_after_s"] = time.perf_counter() - mark
        time.sleep(3)  # the server's model poll (1 s here) picks up the new versions
        after = plan_scores(server, key, scenes, domain)
        log(f"after: {json.dumps(after)}")
    finally:
        server.stop()
    return {
        "command": "benchmarks/bench_product_loop.py " + " ".join(sys.argv[1:]),
        "machine": machine(),
        "load_average_end": load_average(),
        "scenes": {"per_task": args.per_task, "seed": args.scene_seed, "n": len(scenes)},
        "before": before,
        "review": reviewed,
        "after": after,
        "timings": timings,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reviews", type=int, default=100)
    parser.add_argument("--per-task", type=int, default=60)
    parser.add_argument("--scene-seed", type=int, default=7)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--keep", action="store_true", help="keep the scratch data folder")
    parser.add_argument(
        "--data-dir",
        type=Path,
        help="a data folder (kept) where seed-demo and the first pipeline have run: start at 2",
    )
    args = parser.parse_args()
    if args.reviews < 0 or args.per_task < 1:
        parser.error("--reviews must be >= 0 and --per-task >= 1")
    if args.data_dir is not None:
        if not (args.data_dir / "aogplan.db").is_file():
            parser.error(f"--data-dir {args.data_dir}: no aogplan.db there")
        results = run(args, args.data_dir.resolve())
    else:
        with scratch_dir(args.keep, "aogplan-product-loop-") as data_dir:
            results = run(args, data_dir)
    text = json.dumps(results, indent=1)
    if args.json:
        args.json.write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
