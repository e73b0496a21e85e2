"""The durable job queue: jobs are rows of the `jobs` table; no other server is needed.

Life of a job: `queued` -> (claimed by a worker) `running` -> `succeeded` | `failed` |
`cancelled`. Claiming is atomic: on PostgreSQL `SELECT ... FOR UPDATE SKIP LOCKED`, so many
workers can claim at once without waiting on each other; on SQLite the claim runs in a
`BEGIN IMMEDIATE` transaction, which holds the only write lock.

A claim gives the worker a lease (a fresh random token and an expiry time) that its heartbeat
renews. Every write a worker makes about its job names the token, so a worker that lost its
lease (it stalled; its job was handed to another worker) can no longer touch the job. When a
lease expires the job goes back to `queued`, or to `failed` with the reason once it has used
`max_attempts` attempts. Cancelling a queued job is immediate; a running one gets
`cancel_requested`, which its worker sees at the next heartbeat and its trainer between
epochs/batches.

Functions taking a `Session` work inside the caller's transaction (the API's); functions
taking a `Database` run their own short transactions (the worker's).
"""

from __future__ import annotations

import datetime as dt
import secrets
import zlib
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select, text, update
from sqlalchemy.orm import Session

from app.db import Database
from app.jobs import validate_params
from app.models import JOB_ACTIVE_STATES, JOB_STATES, Job, JobLog, utcnow
from app.storage.errors import Conflict, NotFound

# Keep the stored training curve bounded even for a job with thousands of steps.
MAX_HISTORY = 2000


class JobNotFound(NotFound):
    def __init__(self, job_id: int) -> None:
        super().__init__("job", job_id)
        self.job_id = job_id


class JobConflict(Conflict):
    """A request that the job's current state does not allow; `job` is that job."""

    def __init__(self, message: str, job: Job) -> None:
        super().__init__(message, {"id": job.id, "kind": job.kind, "state": job.state})
        self.job = job


class LeaseLost(Exception):
    """The worker's lease on a job ended (expired and re-queued, or the job was finished)."""


@dataclass(frozen=True)
class Claim:
    """What a worker holds while it runs a job."""

    job_id: int
    kind: str
    params: dict
    attempt: int
    token: str
    worker_id: str


@dataclass(frozen=True)
class Heartbeat:
    cancel_requested: bool


def enqueue(
    session: Session,
    kind: str,
    params: dict[str, Any] | None = None,
    *,
    max_attempts: int = 3,
    priority: int = 0,
    allow_parallel: bool = False,
    created_by: str | None = None,
) -> Job:
    """Add a job to the queue.

    `params` are checked against the kind's parameters now (a ValueError names the bad one),
    so a mistake is reported to whoever asked, not discovered by a worker later. One job per
    kind is queued or running at a time unless `allow_parallel`: a second raises JobConflict
    naming the first.
    """
    checked = validate_params(kind, params or {})
    if session.get_bind().dialect.name == "postgresql":
        # Serialize enqueues of one kind so that two requests cannot both see "none active".
        session.execute(
            text("SELECT pg_advisory_xact_lock(:key)"), {"key": zlib.crc32(kind.encode())}
        )
    if not allow_parallel:
        active = session.scalars(
            select(Job)
            .where(Job.kind == kind, Job.state.in_(JOB_ACTIVE_STATES))
            .order_by(Job.id)
            .limit(1)
        ).first()
        if active is not None:
            raise JobConflict(
                f"a {kind} job is already {active.state} (job {active.id}); wait for it, "
                "cancel it, or ask for a parallel run",
                active,
            )
    job = Job(
        kind=kind,
        state="queued",
        params=checked,
        priority=priority,
        max_attempts=max_attempts,
        created_by=created_by,
        progress={},
    )
    session.add(job)
    session.flush()
    return job


def get_job(session: Session, job_id: int) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise JobNotFound(job_id)
    return job


def list_jobs(
    session: Session,
    *,
    state: str | None = None,
    kind: str | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Job], int]:
    """Jobs, newest first, and the total count that matches the filters."""
    if state is not None and state not in JOB_STATES:
        raise ValueError(f"unknown job state {state!r}; allowed: {', '.join(JOB_STATES)}")
    query = select(Job)
    if state is not None:
        query = query.where(Job.state == state)
    if kind is not None:
        query = query.where(Job.kind == kind)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    jobs = list(session.scalars(query.order_by(Job.id.desc()).limit(limit).offset(offset)))
    return jobs, total


def job_logs(session: Session, job_id: int, *, after_id: int = 0, limit: int = 500) -> list[JobLog]:
    """A job's log lines in order; `after_id` pages (or tails) through them."""
    return list(
        session.scalars(
            select(JobLog)
            .where(JobLog.job_id == job_id, JobLog.id > after_id)
            .order_by(JobLog.id)
            .limit(limit)
        )
    )


def cancel(session: Session, job_id: int) -> Job:
    """Cancel a job: a queued one at once; a running one when its worker next checks.

    The row is locked first: on PostgreSQL a claim in progress commits before the state is
    read, so a job a worker has just taken is asked to stop, never marked cancelled under it.
    """
    job = session.get(Job, job_id, with_for_update=True, populate_existing=True)
    if job is None:
        raise JobNotFound(job_id)
    if job.state == "queued":
        job.state = "cancelled"
        job.cancel_requested = True
        job.finished_at = utcnow()
        job.error = "cancelled before it started"
        session.add(JobLog(job_id=job.id, attempt=job.attempts, message="cancelled while queued"))
    elif job.state == "running":
        if not job.cancel_requested:
            job.cancel_requested = True
            session.add(JobLog(job_id=job.id, attempt=job.attempts, message="cancel requested"))
    else:
        raise JobConflict(f"job {job.id} has already ended ({job.state}); nothing to cancel", job)
    session.flush()
    return job


def requeue_expired(session: Session, *, now: dt.datetime | None = None) -> list[int]:
    """Jobs whose worker stopped renewing its lease: back to the queue, or failed at the limit."""
    now = now or utcnow()
    query = select(Job).where(Job.state == "running", Job.lease_expires_at < now)
    if session.get_bind().dialect.name == "postgresql":
        query = query.with_for_update(skip_locked=True)
    changed = []
    for job in session.scalars(query):
        reason = (
            f"worker {job.worker_id} stopped renewing its lease (last heartbeat "
            f"{job.heartbeat_at.isoformat() if job.heartbeat_at else 'never'}) during "
            f"attempt {job.attempts} of {job.max_attempts}"
        )
        if job.cancel_requested:
            job.state, job.error, job.finished_at = "cancelled", "cancelled; " + reason, now
        elif job.attempts >= job.max_attempts:
            job.state, job.error, job.finished_at = "failed", reason, now
        else:
            job.state = "queued"
        job.lease_token = None
        job.lease_expires_at = None
        session.add(JobLog(job_id=job.id, attempt=job.attempts, level="warning", message=reason))
        changed.append(job.id)
    session.flush()
    return changed


def claim(
    database: Database,
    worker_id: str,
    *,
    lease_seconds: float,
    kinds: list[str] | None = None,
    job_id: int | None = None,
) -> Claim | None:
    """Take the next queued job (highest priority, then oldest) and a lease on it, atomically.

    `kinds` limits the worker to some kinds; `job_id` to one job (`aogplan jobs run --local`).
    """
    with database.transaction() as session:
        requeue_expired(session)
        query = select(Job).where(Job.state == "queued")
        if kinds:
            query = query.where(Job.kind.in_(kinds))
        if job_id is not None:
            query = query.where(Job.id == job_id)
        query = query.order_by(Job.priority.desc(), Job.id).limit(1)
        if not database.is_sqlite:
            # Other workers skip the row we hold instead of waiting for it.
            query = query.with_for_update(skip_locked=True)
        job = session.scalars(query).first()
        if job is None:
            return None
        now = utcnow()
        job.state = "running"
        job.attempts += 1
        job.lease_token = secrets.token_hex(16)
        job.lease_expires_at = now + dt.timedelta(seconds=lease_seconds)
        job.heartbeat_at = now
        job.worker_id = worker_id
        job.started_at = job.started_at or now
        job.error = None
        session.add(
            JobLog(
                job_id=job.id,
                attempt=job.attempts,
                message=f"attempt {job.attempts} of {job.max_attempts} on worker {worker_id}",
            )
        )
        return Claim(job.id, job.kind, dict(job.params), job.attempts, job.lease_token, worker_id)


def _held(session: Session, held: Claim) -> Job:
    """The claimed job, locked for this transaction; LeaseLost if the claim no longer holds."""
    query = select(Job).where(
        Job.id == held.job_id, Job.lease_token == held.token, Job.state == "running"
    )
    if session.get_bind().dialect.name == "postgresql":
        query = query.with_for_update()
    job = session.scalars(query).first()
    if job is None:
        raise LeaseLost(f"job {held.job_id}: this worker's lease has ended")
    return job


def check_lease(session: Session, held: Claim) -> Job:
    """For a write outside this module that belongs to a job attempt (registering its model):
    LeaseLost unless the claim still holds; on PostgreSQL the job row stays locked until the
    transaction ends, so no other worker can take the job over before it commits."""
    return _held(session, held)


def heartbeat(database: Database, held: Claim, *, lease_seconds: float) -> Heartbeat:
    """Renew the lease; tells the worker whether someone asked to cancel."""
    with database.transaction() as session:
        now = utcnow()
        result = session.execute(
            update(Job)
            .where(Job.id == held.job_id, Job.lease_token == held.token, Job.state == "running")
            .values(lease_expires_at=now + dt.timedelta(seconds=lease_seconds), heartbeat_at=now)
        )
        if result.rowcount != 1:
            raise LeaseLost(f"job {held.job_id}: this worker's lease has ended")
        cancel_requested = session.scalar(select(Job.cancel_requested).where(Job.id == held.job_id))
        return Heartbeat(cancel_requested=bool(cancel_requested))


def record_progress(
    database: Database,
    held: Claim,
    *,
    step: int | None = None,
    total: int | None = None,
    stage: str | None = None,
    loss: float | None = None,
    metrics: dict | None = None,
    history_entry: dict | None = None,
    partial_result: dict | None = None,
) -> None:
    """Store the job's progress (and append one point to its training curve).

    What is not given stays as it was, except that a new `stage` clears the loss and metrics
    of the previous one (an evaluation has no training loss).
    """
    with database.transaction() as session:
        job = _held(session, held)
        progress = dict(job.progress or {})
        if stage is not None and stage != progress.get("stage"):
            progress.pop("loss", None)
            progress.pop("metrics", None)
            progress["stage"] = stage
        for key, value in (("step", step), ("total", total), ("loss", loss), ("metrics", metrics)):
            if value is not None:
                progress[key] = value
        if history_entry is not None:
            history = list(progress.get("history", []))[-(MAX_HISTORY - 1) :]
            history.append(history_entry)
            progress["history"] = history
        progress["updated_at"] = utcnow().isoformat()
        job.progress = progress
        if partial_result is not None:
            job.result = partial_result


def append_log(database: Database, held: Claim, message: str, *, level: str = "info") -> None:
    with database.transaction() as session:
        session.add(JobLog(job_id=held.job_id, attempt=held.attempt, level=level, message=message))


def _finish(
    database: Database,
    held: Claim,
    state: str,
    *,
    result: dict | None = None,
    error: str | None = None,
) -> None:
    with database.transaction() as session:
        job = _held(session, held)
        job.state = state
        job.finished_at = utcnow()
        job.lease_token = None
        job.lease_expires_at = None
        if result is not None:
            job.result = result
        job.error = error
        message = f"{state}" + (f": {error}" if error else "")
        level = "error" if state == "failed" else "info"
        session.add(JobLog(job_id=job.id, attempt=held.attempt, level=level, message=message))


def complete(database: Database, held: Claim, result: dict) -> None:
    _finish(database, held, "succeeded", result=result)


def fail(database: Database, held: Claim, error: str) -> None:
    _finish(database, held, "failed", error=error)


def mark_cancelled(database: Database, held: Claim, message: str = "cancelled") -> None:
    _finish(database, held, "cancelled", error=message)


def release(database: Database, held: Claim, reason: str) -> None:
    """Hand a job back to the queue without spending an attempt (the worker is shutting down)."""
    with database.transaction() as session:
        job = _held(session, held)
        job.state = "queued"
        job.attempts = max(0, job.attempts - 1)
        job.lease_token = None
        job.lease_expires_at = None
        session.add(
            JobLog(
                job_id=job.id, attempt=held.attempt, level="warning", message=f"released: {reason}"
            )
        )
