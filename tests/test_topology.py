"""Several machines, one PostgreSQL: two `aogplan serve` processes and `aogplan worker`s, each
with its own (initially empty) data directory, share nothing but the database.

- a pipeline run by a worker serves POST /plan on both servers, with the same plans;
- killing that worker mid-job loses nothing: another worker finishes the job, once;
- an image uploaded through one server shows through the other;
- an activation through one server is served by the other within its poll interval.

Every wait is for a state, with a generous deadline; nothing asserts how fast it came.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from api_helpers import PLAN_BODY, free_port
from factories import make_dataset

from app.db import Database, upgrade
from app.security.accounts import create_api_key
from app.storage.domain import install_domain
from ml.household import load_household

REPO = Path(__file__).resolve().parent.parent
TINY_AOG = dict(hidden=16, feature_hidden=16, scorer_hidden=16, batch_size=8, threads=1)
TINY_ACTION = dict(hidden=16, feature_hidden=16, batch_size=8, eval_every=2, curriculum_k=2)
TASKS = ("pour_water", "make_tea", "get_hot_water_pot", "put_clothes_closet")
POLL_SECONDS = 0.5
DEADLINE_S = 180.0  # for states that need a process start or a training run on a busy box

pytestmark = [pytest.mark.slow, pytest.mark.postgres]


def wait_for(predicate: Callable[[], Any], what: str, timeout: float = DEADLINE_S) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out after {timeout}s waiting for {what}"
        time.sleep(0.2)


class Machine:
    """One `aogplan` process with its own data directory, its output collected."""

    def __init__(self, name: str, args: list[str], database_url: str, tmp: Path, **env: str):
        self.name = name
        self.data_dir = tmp / name
        self.data_dir.mkdir()
        environment = {
            k: v for k, v in os.environ.items() if not k.startswith("AOGPLAN_")
        } | {
            "AOGPLAN_DATABASE_URL": database_url,
            "AOGPLAN_DATA_DIR": str(self.data_dir),
            "AOGPLAN_ENVIRONMENT": "test",
            "AOGPLAN_WORKER_IN_PROCESS": "false",
            "AOGPLAN_MODEL_POLL_SECONDS": str(POLL_SECONDS),
            "AOGPLAN_JOB_LEASE_SECONDS": "2",
            "AOGPLAN_JOB_HEARTBEAT_SECONDS": "0.3",
            "AOGPLAN_JOB_POLL_SECONDS": "0.2",
            "PYTHONUNBUFFERED": "1",
            **env,
        }  # fmt: skip
        command = "import sys; from app.cli import main; sys.exit(main())"
        self.process = subprocess.Popen(
            [sys.executable, "-c", command, *args],
            cwd=self.data_dir,
            env=environment,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return f"--- {self.name} ---\n" + "".join(self.lines[-80:])

    def alive(self) -> bool:
        return self.process.poll() is None

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=30)

    def stop(self) -> None:
        if self.alive():
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


class Server(Machine):
    def __init__(self, name: str, database_url: str, tmp: Path, headers: dict[str, str]):
        self.port = free_port()
        super().__init__(
            name, ["serve", "--port", str(self.port), "--log-level", "warning"], database_url, tmp
        )
        self.base = f"http://127.0.0.1:{self.port}"
        self.http = httpx.Client(base_url=self.base, headers=headers, timeout=30)

    def up(self) -> bool:
        assert self.alive(), self.output()
        try:
            return self.http.get("/healthz").status_code == 200
        except httpx.TransportError:
            return False


@pytest.fixture
def machines(tmp_path: Path) -> Iterator[list[Machine]]:
    started: list[Machine] = []
    yield started
    for machine in started:
        machine.stop()
    for machine in started:
        print(machine.output())


@pytest.mark.parametrize("db_url", ["postgres"], indirect=True)
def test_two_servers_and_workers_share_one_postgresql(db_url, tmp_path, machines) -> None:
    database = Database(db_url)
    upgrade(database)
    domain = load_household()
    with database.transaction() as session:
        install_domain(session, domain)
        # Small: the test is about where things are stored, not about learning.
        make_dataset(session, domain, per_task=2, val_per_task=1, pool_per_task=1, tasks=TASKS)
        _, key = create_api_key(session, "api", name="topology test")
    database.dispose()
    headers = {"Authorization": f"Bearer {key}"}

    a = Server("server-a", db_url, tmp_path, headers)
    b = Server("server-b", db_url, tmp_path, headers)
    # The workers pace their epochs (a test-only setting), so that the one that claims the
    # pipeline is surely still training when it is killed.
    workers = [
        Machine(f"worker-{i}", ["worker"], db_url, tmp_path, AOGPLAN_JOB_MIN_EPOCH_SECONDS="0.2")
        for i in (1, 2)
    ]
    machines.extend([a, b, *workers])
    wait_for(lambda: a.up() and b.up(), "both servers to answer")
    assert a.http.get("/readyz").status_code == 503  # nothing trained yet

    created = a.http.post(
        "/api/jobs",
        json={
            "kind": "pipeline",
            "params": {
                "aog_config": {**TINY_AOG, "epochs": 20},
                "action_config": {**TINY_ACTION, "epochs": 2},
                "evaluate_splits": ["val"],
            },
        },
    )
    assert created.status_code == 201, created.text
    job_url = f"/api/jobs/{created.json()['id']}"

    def training_started() -> bool:
        progress = b.http.get(job_url).json()["progress"]  # watched through the other server
        return progress.get("stage") == "train_aog_lstm" and progress.get("step", 0) >= 2

    wait_for(training_started, "a worker to be mid-training")
    holder = a.http.get(job_url).json()["worker_id"]
    (doomed,) = [w for w in workers if f":{w.process.pid}:" in holder]
    (rescuer,) = [w for w in workers if w is not doomed]
    doomed.kill()

    done = wait_for(
        lambda: (j := a.http.get(job_url).json())["state"] in ("succeeded", "failed") and j,
        "the pipeline to finish on the second worker",
    )
    assert done["state"] == "succeeded", done.get("error")
    assert done["attempts"] == 2  # the killed attempt, then the one that finished
    assert f":{rescuer.process.pid}:" in done["worker_id"]
    models = a.http.get("/api/models").json()["data"]
    assert sorted((m["kind"], m["version"]) for m in models) == [
        ("action_lstm", 1),
        ("aog_lstm", 1),
    ]  # the dead attempt registered nothing, nothing was registered twice

    # Both servers, with data directories that never held a checkpoint, serve the models.
    for server in (a, b):
        wait_for(lambda s=server: s.http.get("/readyz").status_code == 200, f"{server.name} ready")
    scenes = [PLAN_BODY] + [
        {**PLAN_BODY, "task": task}
        for task in ("make_tea", "get_hot_water_pot", "pour_water_dispenser")
    ]
    answers = {
        server.name: [server.http.post("/plan", json=body).json() for body in scenes]
        for server in (a, b)
    }
    assert all(answer["plan"] for answer in answers["server-a"]), answers["server-a"]
    assert {answer["model"]["version"] for answer in answers["server-a"]} == {1}
    assert answers["server-a"] == answers["server-b"]
    assert any((tmp_path / "server-b" / "models").rglob("*.pt"))  # fetched into its cache

    # An image uploaded through one server shows through the other.
    from test_artifacts import png

    image = png((40, 90, 160))
    uploaded = a.http.post("/api/scenes/upload", files={"image": ("bench.png", image, "image/png")})
    assert uploaded.status_code == 201, uploaded.text
    through_b = b.http.get(uploaded.json()["image_url"])
    assert through_b.status_code == 200
    assert through_b.content == a.http.get(uploaded.json()["image_url"]).content

    # A second Action-LSTM, trained by the worker and not activated; activated through A.
    second = b.http.post(
        "/api/jobs",
        json={
            "kind": "train_action_lstm",
            "params": {"seed": 1, "config": {**TINY_ACTION, "epochs": 2}, "activate": False},
        },
    )
    assert second.status_code == 201, second.text
    finished = wait_for(
        lambda: (
            (j := b.http.get(f"/api/jobs/{second.json()['id']}").json())["state"]
            in ("succeeded", "failed")
            and j
        ),
        "the second training to finish",
    )
    assert finished["state"] == "succeeded", finished.get("error")
    activated = a.http.post("/api/models/action_lstm/2/activate")
    assert activated.status_code == 200, activated.text
    for server in (b, a):
        wait_for(
            lambda s=server: s.http.post("/plan", json=PLAN_BODY).json()["model"]["version"] == 2,
            f"{server.name} to serve action_lstm v2",
        )
    assert rescuer.alive() and a.alive() and b.alive()
