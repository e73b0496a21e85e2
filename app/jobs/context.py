"""What a job's code sees of the queue: progress, log, cancellation, its settings and database.

The worker builds one `JobContext` per attempt. `should_stop()` turns True when someone asked
to cancel (seen by the heartbeat), when the worker lost its lease, or when the worker is
shutting down; trainers see it through `callbacks(...)` (ml.train.loop.TrainCallbacks) and
stop between epochs/batches.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from app.config import Settings
from app.db import Database
from app.jobs import queue

# Progress writes are throttled: a fast epoch loop must not turn into a write storm.
PROGRESS_INTERVAL_S = 0.5


class JobCancelled(Exception):
    """Raised by `JobContext.check_stop()`; the worker decides what the stop means."""


class JobContext:
    def __init__(self, database: Database, settings: Settings, held: queue.Claim) -> None:
        self.database = database
        self.settings = settings
        self.held = held
        self.job_id = held.job_id
        self.cancel_event = threading.Event()  # a person asked to cancel
        self.lost_event = threading.Event()  # the lease ended: another worker may own the job
        self.shutdown_event = threading.Event()  # this worker is stopping
        self.finished = threading.Event()  # the attempt is over: the heartbeat ends
        self._last_progress = 0.0
        self._pending: dict[str, Any] | None = None
        self.started = time.monotonic()

    # Cancellation -------------------------------------------------------------------------

    def should_stop(self) -> bool:
        return (
            self.cancel_event.is_set() or self.lost_event.is_set() or self.shutdown_event.is_set()
        )

    def check_stop(self) -> None:
        if self.should_stop():
            raise JobCancelled(self.stop_reason())

    def stop_reason(self) -> str:
        if self.lost_event.is_set():
            return "lease lost"
        if self.shutdown_event.is_set():
            return "worker shutting down"
        return "cancelled on request"

    # Progress and log ---------------------------------------------------------------------

    def log(self, message: str, *, level: str = "info") -> None:
        try:
            queue.append_log(self.database, self.held, message, level=level)
        except Exception:
            # A log line must never be what kills a job; a lost lease shows at the next beat.
            pass

    def progress(
        self,
        step: int,
        total: int,
        *,
        stage: str | None = None,
        loss: float | None = None,
        metrics: dict | None = None,
        record: bool = False,
        force: bool = False,
    ) -> None:
        """Report progress; `record` adds the point to the job's stored training curve."""
        entry = None
        if record:
            entry = {"step": step, "total": total, "stage": stage, "loss": loss}
            entry.update({k: v for k, v in (metrics or {}).items() if _is_number(v)})
            entry["elapsed_s"] = round(time.monotonic() - self.started, 3)
        self._pending = dict(step=step, total=total, stage=stage, loss=loss, metrics=metrics)
        # Curve points (one per epoch) are never dropped; plain step updates are throttled.
        if entry is not None or force or step >= total or self._due():
            self.flush(history_entry=entry)

    def _due(self) -> bool:
        return time.monotonic() - self._last_progress >= PROGRESS_INTERVAL_S

    def flush(self, history_entry: dict | None = None) -> None:
        if self._pending is not None:
            queue.record_progress(
                self.database, self.held, history_entry=history_entry, **self._pending
            )
            self._last_progress = time.monotonic()
            self._pending = None

    def save_partial_result(self, result: dict) -> None:
        """Store a result so far (pipeline stages): a re-run after a crash can skip done work."""
        self.flush()
        queue.record_progress(self.database, self.held, partial_result=result)

    def partial_result(self) -> dict:
        """The result a previous attempt stored, if any."""
        with self.database.transaction(readonly=True) as session:
            job = queue.get_job(session, self.job_id)
            return dict(job.result or {})

    def callbacks(self, stage: str) -> Any:
        """An ml.train.loop.TrainCallbacks reporting epochs as this job's progress."""
        return _Callbacks(self, stage)


class _Callbacks:
    def __init__(self, ctx: JobContext, stage: str) -> None:
        self.ctx, self.stage = ctx, stage
        self._epoch_started = time.monotonic()

    def on_epoch(self, epoch: int, total: int, loss: float, metrics: dict) -> None:
        pace = self.ctx.settings.job_min_epoch_seconds
        if pace:
            time.sleep(max(0.0, self._epoch_started + pace - time.monotonic()))
            self._epoch_started = time.monotonic()
        self.ctx.progress(
            epoch,
            total,
            stage=self.stage,
            loss=float(loss),
            metrics={k: v for k, v in metrics.items() if _is_number(v)},
            record=True,
        )

    def should_stop(self) -> bool:
        return self.ctx.should_stop()


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)
