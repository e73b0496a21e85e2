"""Real `aogplan worker` processes: a killed worker's job survives, two never share one job."""

from __future__ import annotations

import datetime as dt
import time

import pytest
from job_helpers import (
    TINY_AOG,
    WorkerProcess,
    enqueue,
    job,
    logs,
    run_in_thread,
    started_training,
    wait_for,
)
from sqlalchemy import select

from app.jobs import queue
from app.jobs.worker import Worker
from app.models import Job, JobLog, ModelVersion

# Real worker processes -------------------------------------------------------------------


@pytest.mark.slow
def test_a_job_survives_its_worker_being_killed(settings, dataset):
    """SIGKILL a real `aogplan worker` mid-training: the lease expires, another worker re-runs
    the job and it completes; the dead attempt left no model version behind."""
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 40}})
    # A short lease: the rescuer must see it expire once the worker is dead.
    worker = WorkerProcess(settings, lease_seconds=2.0).ready()
    try:
        wait_for(started_training(dataset, job_id), 60, "training to start")
    finally:
        worker.kill()
    killed = job(dataset, job_id)
    assert killed.state == "running" and killed.attempts == 1  # nobody knows it died yet

    rescuer = Worker(settings.model_copy(update={"job_lease_seconds": 2.0}), database=dataset)
    thread = run_in_thread(rescuer)
    thread.join(timeout=120)
    done = job(dataset, job_id)
    assert done.state == "succeeded", done.error
    assert done.attempts == 2
    assert done.worker_id == rescuer.worker_id
    assert any("stopped renewing its lease" in line for line in logs(dataset, job_id))
    with dataset.transaction(readonly=True) as session:
        versions = list(session.scalars(select(ModelVersion)))
    assert [(v.version, v.job_id) for v in versions] == [(1, job_id)]


@pytest.mark.slow
def test_two_worker_processes_never_run_the_same_job(settings, dataset):
    ids = [
        enqueue(
            dataset,
            "train_aog_lstm",
            {"seed": i, "config": {**TINY_AOG, "epochs": 3}, "activate": False},
            allow_parallel=True,
        )
        for i in range(4)
    ]
    workers = [WorkerProcess(settings, "--exit-when-idle", "--id", f"proc{i}") for i in range(2)]
    for worker in workers:
        assert worker.wait(timeout=180) == 0, worker.output()
    with dataset.transaction(readonly=True) as session:
        jobs = list(session.scalars(select(Job).where(Job.id.in_(ids))))
        claims = list(
            session.scalars(select(JobLog.message).where(JobLog.message.like("attempt %")))
        )
        versions = sorted(session.scalars(select(ModelVersion.version)))
    assert all(j.state == "succeeded" for j in jobs), [(j.id, j.state, j.error) for j in jobs]
    assert all(j.attempts == 1 for j in jobs)
    assert len(claims) == len(ids)  # one claim per job, never two
    assert {j.worker_id for j in jobs} == {"proc0", "proc1"}  # both really competed
    assert versions == list(range(1, 5))  # registry numbering stays consistent under races


def test_heartbeats_keep_a_long_job_alive_past_its_lease(settings, dataset):
    """A job that runs longer than its lease is not re-queued while its worker is alive."""
    # A beat every 0.2 s against a 4 s lease: only a worker stalled for 4 s would lose it.
    short = settings.model_copy(update={"job_lease_seconds": 4.0, "job_heartbeat_seconds": 0.2})
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 5000}})
    thread = run_in_thread(Worker(short, database=dataset))
    wait_for(started_training(dataset, job_id), 60, "training to start")
    time.sleep(6.0)  # past the lease it was first given
    assert queue.claim(dataset, "intruder", lease_seconds=1) is None
    current = job(dataset, job_id)
    assert (current.state, current.attempts) == ("running", 1)
    assert current.lease_expires_at > dt.datetime.now(dt.UTC)
    with dataset.transaction() as session:
        queue.cancel(session, job_id)
    thread.join(timeout=30)
