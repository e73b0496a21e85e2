"""Helpers of the job tests: enqueue and read jobs, wait for a state, a real worker process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

from api_helpers import wait_until

from app.config import Settings
from app.db import Database
from app.jobs import queue
from app.jobs.worker import Worker
from app.models import Job

REPO = Path(__file__).resolve().parent.parent
# A model small enough that an epoch takes milliseconds.
TINY_AOG = dict(hidden=16, feature_hidden=16, scorer_hidden=16, batch_size=8, threads=1)


def enqueue(database: Database, kind: str, params: dict | None = None, **options) -> int:
    with database.transaction() as session:
        return queue.enqueue(session, kind, params or {}, **options).id


def job(database: Database, job_id: int) -> Job:
    with database.transaction(readonly=True) as session:
        return queue.get_job(session, job_id)


def logs(database: Database, job_id: int) -> list[str]:
    with database.transaction(readonly=True) as session:
        return [line.message for line in queue.job_logs(session, job_id)]


def wait_for(predicate, timeout: float, what: str, interval: float = 0.05):  # type: ignore[no-untyped-def]
    return wait_until(predicate, timeout, interval, what=what)


def run_in_thread(worker: Worker) -> threading.Thread:
    """Run `worker` for one job in a daemon thread."""
    thread = threading.Thread(target=worker.run_forever, kwargs={"max_jobs": 1}, daemon=True)
    thread.start()
    return thread


def started_training(database: Database, job_id: int):  # type: ignore[no-untyped-def]
    """A predicate for wait_for: the job has reported its second training step."""
    return lambda: job(database, job_id).progress.get("step", 0) >= 2


def _worker_env(settings: Settings, lease_seconds: float) -> dict[str, str]:
    return {
        **os.environ,
        "AOGPLAN_DATABASE_URL": settings.database_url,
        "AOGPLAN_DATA_DIR": str(settings.data_dir),
        "AOGPLAN_ENVIRONMENT": "test",
        "AOGPLAN_JOB_LEASE_SECONDS": str(lease_seconds),
        "AOGPLAN_JOB_HEARTBEAT_SECONDS": "0.3",
        "AOGPLAN_JOB_POLL_SECONDS": "0.1",
        "PYTHONUNBUFFERED": "1",
    }


class WorkerProcess:
    """A real `aogplan worker` subprocess whose output is collected as it comes."""

    def __init__(self, settings: Settings, *args: str, lease_seconds: float = 20.0) -> None:
        # A long lease by default: a loaded machine can starve a live worker's heartbeat for
        # seconds, and an expired lease lets another worker run the same job a second time.
        command = "import sys; from app.cli import main; sys.exit(main())"
        self.process = subprocess.Popen(
            [sys.executable, "-c", command, "worker", *args],
            cwd=REPO,
            env=_worker_env(settings, lease_seconds),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def ready(self) -> WorkerProcess:
        ready = wait_for(
            lambda: (
                any("waiting for jobs" in line for line in self.lines)
                or self.process.poll() is not None
            ),
            60,
            "the worker to start",
        )
        assert ready and self.process.poll() is None, self.output()
        return self

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return "".join(self.lines)

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=10)

    def wait(self, timeout: float) -> int:
        try:
            return self.process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"worker did not exit in {timeout}s:\n{self.output()}") from None
