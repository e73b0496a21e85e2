"""Workers: claim a job, run it with a heartbeat renewing its lease, record how it ended.

`aogplan worker` runs one standalone (on this machine or another, against the same database);
the service starts one in-process with `start_in_process_worker` unless
`AOGPLAN_WORKER_IN_PROCESS=false`. SIGTERM / SIGINT stop a standalone worker gracefully: its
running job stops at the next epoch and goes back to the queue for another worker.

How a job ends:
- its `run` returns -> `succeeded` with the returned result;
- a cancel was requested and the trainer stopped -> `cancelled`;
- the worker is shutting down -> the job is released to the queue (no attempt spent);
- a ValueError (bad data or parameters a user can fix) -> `failed` with that message;
- any other exception -> `failed` with the exception and its traceback in the job log;
- the worker dies -> nothing is written; the lease expires and another worker re-runs it.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import traceback
import uuid

from app.config import Settings
from app.db import Database, get_database
from app.jobs import kind_module, queue
from app.jobs.context import JobCancelled, JobContext
from app.storage import blobs
from ml.train.loop import TrainingCancelled

log = logging.getLogger(__name__)

# How often an idle worker deletes unreferenced blobs (at most; sooner with a short grace).
GC_INTERVAL_S = 600.0


def default_worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


class Worker:
    """Runs jobs from the queue, one at a time."""

    def __init__(
        self,
        settings: Settings,
        *,
        database: Database | None = None,
        worker_id: str | None = None,
        kinds: list[str] | None = None,
    ) -> None:
        self.settings = settings
        self.database = database or get_database(settings)
        self.worker_id = worker_id or default_worker_id()
        self.kinds = kinds
        self.stop_event = threading.Event()
        self.current: JobContext | None = None
        self._next_collection = 0.0

    def stop(self) -> None:
        """Ask the loop to end; a running job stops at its next check and is re-queued."""
        self.stop_event.set()
        if self.current is not None:
            self.current.shutdown_event.set()

    def run_once(self, job_id: int | None = None) -> bool:
        """Claim and run one job (or job `job_id`); False when there was nothing to claim."""
        held = queue.claim(
            self.database,
            self.worker_id,
            lease_seconds=self.settings.job_lease_seconds,
            kinds=self.kinds,
            job_id=job_id,
        )
        if held is None:
            return False
        self._run(held)
        return True

    def run_forever(self, *, max_jobs: int | None = None, exit_when_idle: bool = False) -> int:
        """Loop until stopped (or `max_jobs` ran / the queue is empty); returns jobs run."""
        done = 0
        while not self.stop_event.is_set():
            try:
                ran = self.run_once()
            except Exception:
                # The database may be restarting; keep the worker alive and try again.
                log.exception("worker %s: claiming failed; retrying", self.worker_id)
                ran = False
            if ran:
                done += 1
                if max_jobs is not None and done >= max_jobs:
                    break
                continue
            if exit_when_idle:
                break
            self._collect_garbage_if_due()
            self.stop_event.wait(self.settings.job_poll_seconds)
        return done

    def _collect_garbage_if_due(self) -> None:
        """When idle, now and then: delete stored bytes nothing refers to any more."""
        now = time.monotonic()
        if now < self._next_collection:
            return
        self._next_collection = now + min(GC_INTERVAL_S, self.settings.blob_grace_seconds)
        try:
            blobs.collect_garbage(self.database, grace_seconds=self.settings.blob_grace_seconds)
        except Exception:
            log.exception("worker %s: collecting unreferenced blobs failed", self.worker_id)

    def _run(self, held: queue.Claim) -> None:
        ctx = JobContext(self.database, self.settings, held)
        self.current = ctx
        if self.stop_event.is_set():
            ctx.shutdown_event.set()
        beat = threading.Thread(
            target=self._heartbeat, args=(ctx,), name=f"heartbeat-{held.job_id}", daemon=True
        )
        beat.start()
        try:
            outcome = self._execute(ctx)
        finally:
            self.current = None
            ctx.finished.set()
            beat.join(timeout=30)
        log.info("job %s (%s): %s", held.job_id, held.kind, outcome)

    def _execute(self, ctx: JobContext) -> str:
        held = ctx.held
        try:
            module = kind_module(held.kind)
            params = module.Params.model_validate(held.params)
            result = module.run(ctx, params)
            ctx.flush()
            queue.complete(self.database, held, result or {})
            return "succeeded"
        except (JobCancelled, TrainingCancelled) as exc:
            return self._stopped(ctx, str(exc))
        except queue.LeaseLost:
            return "lease lost; the job belongs to another attempt now"
        except ValueError as exc:
            return self._failed(ctx, str(exc))
        except Exception as exc:
            ctx.log(traceback.format_exc(), level="error")
            return self._failed(ctx, f"{type(exc).__name__}: {exc}")

    def _stopped(self, ctx: JobContext, detail: str) -> str:
        try:
            if ctx.lost_event.is_set():
                return "stopped: lease lost"
            if ctx.cancel_event.is_set():
                queue.mark_cancelled(self.database, ctx.held, f"cancelled on request ({detail})")
                return "cancelled"
            queue.release(self.database, ctx.held, "worker shutting down")
            return "released to the queue"
        except queue.LeaseLost:
            return "stopped: lease lost"

    def _failed(self, ctx: JobContext, error: str) -> str:
        try:
            queue.fail(self.database, ctx.held, error)
        except queue.LeaseLost:
            return "failed after its lease was lost"
        return f"failed: {error}"

    def _heartbeat(self, ctx: JobContext) -> None:
        while not ctx.finished.wait(self.settings.job_heartbeat_seconds):
            try:
                beat = queue.heartbeat(
                    self.database, ctx.held, lease_seconds=self.settings.job_lease_seconds
                )
            except queue.LeaseLost:
                ctx.lost_event.set()
                return
            except Exception:
                log.exception("job %s: heartbeat failed; retrying", ctx.job_id)
                continue
            if beat.cancel_requested:
                ctx.cancel_event.set()


class WorkerThread:
    """The in-process worker of the service: a daemon thread running a Worker loop."""

    def __init__(self, settings: Settings, database: Database | None = None) -> None:
        self.worker = Worker(settings, database=database, worker_id=default_worker_id() + ":web")
        self.thread = threading.Thread(
            target=self.worker.run_forever, name="aogplan-worker", daemon=True
        )

    def start(self) -> WorkerThread:
        self.thread.start()
        return self

    def stop(self, timeout: float = 30.0) -> None:
        self.worker.stop()
        self.thread.join(timeout=timeout)


def start_in_process_worker(
    settings: Settings, database: Database | None = None
) -> WorkerThread | None:
    """Start the service's worker thread if the settings ask for one (the default)."""
    if not settings.worker_in_process:
        return None
    return WorkerThread(settings, database).start()
