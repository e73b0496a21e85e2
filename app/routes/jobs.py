"""/api/jobs: start background jobs (training, generation, evaluation, the pipeline), watch
their progress and log, cancel them. The durable queue is app.jobs.queue; a worker runs them.
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request

from app.deps import ReadSessionDep, SessionDep, require
from app.errors import ApiError, invalid
from app.jobs import queue
from app.models import Job, utcnow
from app.schemas import (
    MAX_INT,
    ErrorResponse,
    IdPath,
    JobCreate,
    JobDetail,
    JobKind,
    JobPublic,
    JobsPublic,
    JobState,
    Limit,
    Offset,
)
from app.security.enforce import recorded_as

router = APIRouter(prefix="/api/jobs", tags=["jobs"])

NOT_FOUND = {404: {"model": ErrorResponse, "description": "No job with that id."}}


def job_public(job: Job, *, now: dt.datetime | None = None) -> dict[str, Any]:
    """A job row with its progress fraction, elapsed time and an ETA derived from them."""
    now = now or utcnow()
    progress = dict(job.progress or {})
    step, total = progress.get("step"), progress.get("total")
    fraction = None
    if isinstance(step, int | float) and isinstance(total, int | float) and total > 0:
        fraction = max(0.0, min(1.0, step / total))
    elapsed = eta = None
    if job.started_at is not None:
        elapsed = ((job.finished_at or now) - job.started_at).total_seconds()
        if job.state == "running" and fraction and fraction > 0:
            eta = elapsed * (1 - fraction) / fraction
    return {
        "id": job.id,
        "kind": job.kind,
        "state": job.state,
        "params": job.params or {},
        "priority": job.priority,
        "attempts": job.attempts,
        "max_attempts": job.max_attempts,
        "cancel_requested": bool(job.cancel_requested),
        "progress": progress,
        "fraction": fraction,
        "elapsed_s": elapsed,
        "eta_s": eta,
        "result": job.result,
        "error": job.error,
        "worker_id": job.worker_id,
        "created_by": job.created_by,
        "created_at": job.created_at,
        "started_at": job.started_at,
        "finished_at": job.finished_at,
    }


@router.post(
    "",
    status_code=201,
    response_model=JobPublic,
    dependencies=[Depends(require("jobs"))],
    responses={
        409: {"model": ErrorResponse, "description": "A job of this kind is already active."},
        422: {"model": ErrorResponse, "description": "Unknown kind or a bad parameter."},
    },
)
def create_job(body: JobCreate, session: SessionDep, request: Request) -> dict[str, Any]:
    """Queue a job; `{"kind": "pipeline"}` trains both models, generates and evaluates."""
    try:
        job = queue.enqueue(
            session,
            body.kind,
            body.params,
            priority=body.priority,
            allow_parallel=body.allow_parallel,
            created_by=recorded_as(request, None),
        )
    except queue.JobConflict as exc:
        raise ApiError(409, str(exc), detail={"job": _jsonable(job_public(exc.job))}) from None
    except ValueError as exc:
        raise invalid(["body", "params"], str(exc)) from None
    return job_public(job)


@router.get("", response_model=JobsPublic, dependencies=[Depends(require("read"))])
def list_jobs(
    session: ReadSessionDep,
    state: JobState | None = None,
    kind: JobKind | None = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> dict[str, Any]:
    """Jobs, newest first, with filters by state and kind."""
    jobs, count = queue.list_jobs(session, state=state, kind=kind, limit=limit, offset=offset)
    now = utcnow()
    return {"data": [job_public(job, now=now) for job in jobs], "count": count}


@router.get(
    "/{job_id}",
    response_model=JobDetail,
    dependencies=[Depends(require("read"))],
    responses=NOT_FOUND,
)
def get_job(
    job_id: IdPath,
    session: ReadSessionDep,
    log_after: Annotated[
        int, Query(ge=0, le=MAX_INT, description="Only log lines after this id.")
    ] = 0,
) -> dict[str, Any]:
    """One job: state, progress (step / total, loss, metrics, curve), ETA, result, log."""
    job = _get(session, job_id)
    lines = queue.job_logs(session, job_id, after_id=log_after, limit=500)
    body = job_public(job)
    body["log"] = [
        {"id": x.id, "attempt": x.attempt, "at": x.at, "level": x.level, "message": x.message}
        for x in lines
    ]
    return body


@router.post(
    "/{job_id}/cancel",
    response_model=JobPublic,
    dependencies=[Depends(require("jobs"))],
    responses={
        **NOT_FOUND,
        409: {"model": ErrorResponse, "description": "The job has already ended."},
    },
)
def cancel_job(job_id: IdPath, session: SessionDep) -> dict[str, Any]:
    """Cancel: a queued job at once, a running one at its next epoch/batch boundary."""
    try:
        job = queue.cancel(session, job_id)
    except queue.JobNotFound as exc:
        raise ApiError(404, str(exc)) from None
    except queue.JobConflict as exc:
        raise ApiError(409, str(exc), detail={"job": _jsonable(job_public(exc.job))}) from None
    return job_public(job)


def _get(session: Any, job_id: int) -> Job:
    try:
        return queue.get_job(session, job_id)
    except queue.JobNotFound as exc:
        raise ApiError(404, str(exc)) from None


def _jsonable(data: dict[str, Any]) -> dict[str, Any]:
    return JobPublic.model_validate(data).model_dump(mode="json")
