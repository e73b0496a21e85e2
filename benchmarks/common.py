"""What the speed benchmarks share: the machine's description, medians, the
benchmark data, the 10-object request bodies, models in a registry and a server process.

Not a benchmark itself; `bench_serving.py` and `bench_training.py` import it (run them from the
repository root with .venv/bin/python, see benchmarks/README.md).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import platform
import shutil
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from ml.models import SERVED_KINDS  # noqa: E402 - after the repository is on sys.path

# The two model kinds the service serves, and the file names a checkpoint folder may use:
# ours (bench_training.py --save) or `aogplan bench`'s (<config>-<kind>.pt).
KINDS = SERVED_KINDS
CHECKPOINT_NAMES = {kind: (f"{kind}.pt", f"ours-{kind}.pt") for kind in KINDS}


def load_average() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def speed_gauge() -> float:
    """Seconds a fixed pure-Python loop (2 million additions) takes now, the best of three:
    the speed the machine lends right now. On a shared virtual machine it moves by up to 2x
    within minutes, and every figure with it; read at a benchmark's start and end, it says
    whether two runs' figures can be compared at all (lower is faster)."""
    best = math.inf
    for _ in range(3):
        started = time.perf_counter()
        total = 0
        for i in range(2_000_000):
            total += i
        best = min(best, time.perf_counter() - started)
    return round(best, 3)


def conditions(results: dict[str, Any]) -> str:
    """The machine's load and speed at a run's start and end, as its report says them."""
    start, end = results["machine"], results
    return (
        f"load average at start {start['load_average']}, at end {end['load_average_end']}; "
        f"speed gauge at start {start.get('speed_gauge_s')} s, "
        f"at end {end.get('speed_gauge_end_s')} s"
    )


def machine() -> dict[str, Any]:
    """What a reader needs to compare figures: cores, load, speed now, versions."""
    import torch

    return {
        "nproc": len(os.sched_getaffinity(0)),
        "cpu": _cpu_model(),
        "load_average": load_average(),
        "speed_gauge_s": speed_gauge(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_threads_default": torch.get_num_threads(),
        "platform": platform.platform(),
    }


def _cpu_model() -> str:
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')} load {load_average()[0]:.1f}] {message}", flush=True)


# -- data --------------------------------------------------------------------------------


def benchmark_data(seed: int, data_dir: Path | None, scratch: Path) -> Path:
    """The benchmark splits: `data_dir` if given, else built (no images) under `scratch`."""
    if data_dir is not None:
        if not (data_dir / "train.jsonl").is_file():
            raise SystemExit(f"--data {data_dir}: no train.jsonl (aogplan data build --out ...)")
        return data_dir
    from ml.household.dataset import build_benchmark

    out = scratch / "benchmark"
    build_benchmark(seed=seed, out_dir=out, images=False)
    return out


def read_splits(data_dir: Path, domain: Any, names: Sequence[str]) -> dict[str, list[Any]]:
    from ml.household.dataset import read_split

    return {name: read_split(data_dir / f"{name}.jsonl", domain) for name in names}


def ten_object_bodies(domain: Any, rows: Sequence[Any], n: int, seed: int) -> list[dict]:
    """`n` POST /plan bodies, each a benchmark scene padded to 10 objects.

    The issue measures a 10-object scene; the benchmark's own scenes hold 2-9, so each body takes
    a pool scene and adds distractors of classes it lacks (random box inside the image, random
    states), then shuffles the objects as a detector would list them. Bodies differ, so no
    cache keyed by the scene turns the load into repeats of one request.
    """
    rng = np.random.default_rng(seed)
    vocabulary = domain.vocabulary
    bodies = []
    for i in range(n):
        row = rows[int(rng.integers(len(rows)))] if i >= len(rows) else rows[i]
        scene = row.scene.to_dict()
        have = {o["class"] for o in scene["objects"]}
        missing = [c for c in vocabulary.class_names if c not in have]
        rng.shuffle(missing)
        for cls in missing[: max(0, 10 - len(scene["objects"]))]:
            # Rounded as a detector's output would be; down, so that x + w stays <= 1.
            w, h = (round(float(v), 4) for v in rng.uniform(0.05, 0.15, size=2))
            x, y = (math.floor(float(rng.uniform(0, 1 - s)) * 1e4) / 1e4 for s in (w, h))
            attributes = {
                spec.name: str(rng.choice(spec.values)) for spec in vocabulary.attributes_of(cls)
            }
            scene["objects"].append({"class": cls, "bbox": [x, y, w, h], "attributes": attributes})
        scene["objects"] = [scene["objects"][j] for j in rng.permutation(len(scene["objects"]))]
        bodies.append({"task": row.task, "scene": scene, "decoder": "constrained"})
    return bodies


# -- models ------------------------------------------------------------------------------


def find_checkpoints(folder: Path) -> dict[str, Path]:
    found = {}
    for kind, names in CHECKPOINT_NAMES.items():
        for name in names:
            if (folder / name).is_file():
                found[kind] = folder / name
                break
        else:
            raise SystemExit(
                f"--checkpoints {folder}: no {' or '.join(names)} "
                "(bench_training.py --save DIR or aogplan bench --out DIR writes them)"
            )
    return found


def quick_models(domain: Any, data_dir: Path, seed: int) -> dict[str, Any]:
    """A few epochs of the product's configuration ("ours"): serving speed depends on the
    architecture, not on how well trained it is, so a short schedule is enough here."""
    from ml.household.benchmark.schedule import QUICK, action_config, aog_config, to_annotated
    from ml.train.action_lstm import train_action_lstm
    from ml.train.aog_lstm import train_aog_lstm

    splits = read_splits(data_dir, domain, ("train", "val"))
    train = [r.plan_sample() for r in splits["train"]]
    val = [r.plan_sample() for r in splits["val"]]
    aog = train_aog_lstm(
        domain,
        to_annotated(domain, train),
        to_annotated(domain, val),
        aog_config("ours", 3),
        seed=seed,
    ).model
    config = action_config("ours", QUICK, epochs=2)
    action = train_action_lstm(domain, train, [], val, config, seed=seed).model
    return {"action_lstm": action, "aog_lstm": aog}


def prepare_service(data_dir: Path, models: dict[str, Any]) -> str:
    """Migrate a fresh data folder, install the household domain, register and activate the
    models through app.registry (as a training job does) and make a `plan` API key."""
    from app import registry
    from app.config import Settings
    from app.db import get_database, upgrade
    from app.security.accounts import create_api_key
    from app.storage.domain import current_domain, install_domain
    from ml.household import load_household

    settings = Settings(environment="test", data_dir=data_dir)
    database = get_database(settings)
    upgrade(database)
    with database.transaction() as session:
        install_domain(session, load_household())
        domain = current_domain(session)
    for kind, model in models.items():
        registry.save_model(
            database,
            settings,
            kind=kind,
            model=model,
            domain=domain,
            config=model.config.to_dict(),
            data_ids={},
            metrics={},
            activate=True,
        )
    with database.transaction() as session:
        _, key = create_api_key(session, "plan", "speed benchmark")
    database.dispose()
    return key


class Server:
    """`aogplan serve` (one uvicorn worker) on 127.0.0.1 and a free port, as a subprocess."""

    def __init__(self, data_dir: Path, env: dict[str, str], name: str) -> None:
        self.data_dir, self.name = data_dir, name
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_")}
        self.env.update(
            AOGPLAN_DATA_DIR=str(data_dir),
            AOGPLAN_ENVIRONMENT="test",
            AOGPLAN_WORKER_IN_PROCESS="false",  # nothing but /plan runs in the measured process
            AOGPLAN_MODEL_POLL_SECONDS="60",
            AOGPLAN_MIGRATE_ON_START="false",
            **env,
        )
        self.log_path = data_dir / f"server-{name}.log"
        self.process: subprocess.Popen | None = None
        self._http: Any = None

    def start(self, timeout: float = 120.0) -> None:
        import httpx

        aogplan = Path(sys.executable).parent / "aogplan"
        command = [str(aogplan), "serve", "--host", "127.0.0.1", "--port", str(self.port)]
        command += ["--log-level", "warning"]
        with self.log_path.open("w") as out:
            self.process = subprocess.Popen(
                command, env=self.env, stdout=out, stderr=subprocess.STDOUT
            )
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise SystemExit(f"server {self.name} exited:\n{self.log_path.read_text()[-3000:]}")
            with contextlib.suppress(httpx.HTTPError):
                ready = httpx.get(f"{self.url}/readyz", timeout=2)
                if ready.status_code == 200:
                    return
            time.sleep(0.2)
        raise SystemExit(f"server {self.name} not ready within {timeout:.0f}s")

    def memory(self) -> dict[str, float]:
        """Resident set size now and at its peak (MiB), from /proc: the server's, and beside
        it the sums over its planner processes (of each one's peak, for the peak)."""
        assert self.process is not None
        out: dict[str, float] = {}
        names = {"VmRSS": "rss_mib", "VmHWM": "peak_rss_mib"}
        for pid in _process_tree(self.process.pid):
            prefix = "" if pid == self.process.pid else "planners_"
            with contextlib.suppress(OSError):
                for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                    key, _, value = line.partition(":")
                    if key in names:
                        name = prefix + names[key]
                        out[name] = out.get(name, 0.0) + int(value.split()[0]) / 1024
        return out

    def cpu_seconds(self) -> float:
        """User + system CPU time the server has used so far (all its threads, and its
        planner processes), from /proc.

        On a shared machine requests/s depend on what else runs; CPU time per request much
        less, so the benchmark reports both."""
        assert self.process is not None
        return sum(_cpu_seconds(pid) for pid in _process_tree(self.process.pid))

    def wait_planner_processes(self, timeout: float = 120) -> int:
        """Wait until every planner process the server runs (GET /readyz) has started; how
        many there are (0 for a server without any, or one from before they existed)."""
        import httpx

        deadline = time.monotonic() + timeout
        while True:
            body = httpx.get(f"{self.url}/readyz", timeout=10).json()
            workers = body.get("planner_processes") or {"configured": 0, "running": 0}
            if workers["running"] >= workers["configured"] or time.monotonic() > deadline:
                return int(workers["running"])
            time.sleep(0.2)

    def http(self) -> Any:
        """An httpx client kept for this server (its connection kept alive between calls)."""
        import httpx

        if self._http is None:
            self._http = httpx.Client(timeout=300)
        return self._http

    def stop(self) -> None:
        if self._http is not None:
            self._http.close()
            self._http = None
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


def _cpu_seconds(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:  # it ended since it was listed
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def _process_tree(root: int) -> list[int]:
    """`root` and every process below it (its planner processes), from /proc."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(parent, []).append(int(entry.name))
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo.extend(children.get(pid, []))
    return tree


def post_batch(
    server: Server,
    key: str,
    requests: list[dict],
    timing: dict[str, float] | None = None,
    *,
    fresh_client: bool = False,
) -> tuple[list[dict], float, float]:
    """POST /plan/batch with `key`: (results, seconds, server CPU ms per plan); SystemExit
    naming the server and the status when it is refused.

    `seconds` is the exchange: from sending the body to holding the response's bytes, on the
    server's kept-alive connection (`Server.http`), as a bulk client holds one. The client's
    own JSON (encoding 1,000 bodies, ~25 ms of Python on this machine, and decoding the
    answer, ~10 ms) is outside it, since no server change moves it; `timing` (if given) gets
    `with_client_json`, the seconds with it. `fresh_client`: a new httpx client for the one
    request (`httpx.post`), as a script that keeps no connection sends it: its construction
    (~30 ms: it loads the CA bundle, plain HTTP or not) inside both figures."""
    import httpx

    url = f"{server.url}/plan/batch"
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    started_all = time.perf_counter()
    content = json.dumps({"requests": requests}, separators=(",", ":")).encode()
    cpu = server.cpu_seconds()
    started = time.perf_counter()
    if fresh_client:
        response = httpx.post(url, content=content, headers=headers, timeout=300)
    else:
        response = server.http().post(url, content=content, headers=headers)
    seconds = time.perf_counter() - started
    if response.status_code != 200:
        raise SystemExit(
            f"{server.name}: POST /plan/batch {response.status_code} {response.text[:500]}"
        )
    cpu_ms = (server.cpu_seconds() - cpu) * 1000 / len(requests)
    results = json.loads(response.content)["results"]
    if timing is not None:
        timing["with_client_json"] = time.perf_counter() - started_all
    return results, seconds, cpu_ms


@contextlib.contextmanager
def scratch_dir(keep: bool, prefix: str) -> Iterator[Path]:
    path = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield path
    finally:
        if keep:
            print(f"kept {path}", flush=True)
        else:
            shutil.rmtree(path, ignore_errors=True)


def write_json(path: Path | None, results: dict[str, Any]) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {path}", flush=True)


# -- profiles ----------------------------------------------------------------------------


def py_spy() -> str | None:
    """py-spy, if installed (`pip install py-spy` into the venv; for profiling only)."""
    candidate = Path(sys.executable).parent / "py-spy"
    return str(candidate) if candidate.exists() else shutil.which("py-spy")


def start_profile(pid: int, seconds: float, out: Path) -> subprocess.Popen:
    """py-spy sampling `pid` (all threads, native frames off) into collapsed stacks at `out`."""
    tool = py_spy()
    if tool is None:
        raise SystemExit("--profile needs py-spy: .venv/bin/pip install py-spy")
    command = [tool, "record", "-p", str(pid), "-d", str(max(1, round(seconds))), "-r", "200"]
    command += ["-f", "raw", "-o", str(out), "--nonblocking"]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def summarize_profile(path: Path, top: int = 25) -> list[tuple[str, float, float]]:
    """(function, own share, inclusive share) of the samples in a collapsed-stack file, the
    largest inclusive shares first; idle threads (waiting on a lock, a selector or a queue) are
    left out, so the shares are of the time spent working."""
    own: dict[str, int] = {}
    inclusive: dict[str, int] = {}
    total = 0
    # The innermost frame of a thread that waits (for a socket, a lock, a queue, a sleep).
    idle = ("select (selectors.py", "wait (threading.py", "get (queue.py", "_run_once (uv")
    for line in path.read_text().splitlines():
        stack, _, count_text = line.rpartition(" ")
        if not stack or not count_text.isdigit():
            continue
        frames = [f.strip() for f in stack.split(";") if f.strip()]
        if not frames or any(i in frames[-1] for i in idle):
            continue
        count = int(count_text)
        total += count
        own[frames[-1]] = own.get(frames[-1], 0) + count
        for frame in set(frames):
            inclusive[frame] = inclusive.get(frame, 0) + count
    ranked = sorted(inclusive, key=lambda f: -inclusive[f])[:top]
    return [(f, own.get(f, 0) / max(total, 1), inclusive[f] / max(total, 1)) for f in ranked]
