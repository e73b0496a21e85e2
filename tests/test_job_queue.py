"""The job queue on SQLite and PostgreSQL: parameters, claims, leases, cancel, listing."""

from __future__ import annotations

import threading
import time

import pytest
from job_helpers import enqueue, job

from app.jobs import queue

# The queue -------------------------------------------------------------------------------


def test_enqueue_checks_the_kind_and_its_parameters(database):
    with pytest.raises(ValueError, match="unknown job kind 'train'; allowed: train_aog_lstm"):
        enqueue(database, "train")
    with pytest.raises(ValueError, match=r"split: Input should be 'test'.*\(got 'tset'\)"):
        enqueue(database, "evaluate", {"split": "tset"})
    with pytest.raises(ValueError, match="epoch: Extra inputs are not permitted"):
        enqueue(database, "train_aog_lstm", {"epoch": 3})
    job_id = enqueue(database, "evaluate", {"split": "val"})
    assert job(database, job_id).params == {
        "kind": "action_lstm",
        "version": None,
        "split": "val",
        "decoder": None,
    }


def test_one_active_job_per_kind_unless_asked_for_parallel(database):
    first = enqueue(database, "evaluate")
    with pytest.raises(queue.JobConflict, match=f"already queued \\(job {first}\\)"):
        enqueue(database, "evaluate")
    second = enqueue(database, "evaluate", allow_parallel=True)
    enqueue(database, "train_aog_lstm")  # another kind is independent
    assert second > first


def test_claim_takes_the_highest_priority_then_the_oldest(database):
    low = enqueue(database, "evaluate")
    high = enqueue(database, "train_aog_lstm", priority=5)
    first = queue.claim(database, "w1", lease_seconds=30)
    second = queue.claim(database, "w1", lease_seconds=30)
    assert (first.job_id, second.job_id) == (high, low)
    assert queue.claim(database, "w1", lease_seconds=30) is None
    running = job(database, high)
    assert (running.state, running.attempts, running.worker_id) == ("running", 1, "w1")


def test_concurrent_claims_take_every_job_exactly_once(database):
    ids = {enqueue(database, "evaluate", allow_parallel=True) for _ in range(30)}
    claimed: list[int] = []
    lock = threading.Lock()

    def claimer(name: str) -> None:
        while (held := queue.claim(database, name, lease_seconds=30)) is not None:
            with lock:
                claimed.append(held.job_id)

    threads = [threading.Thread(target=claimer, args=(f"w{i}",)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(claimed) == sorted(ids)


def test_an_expired_lease_requeues_the_job_then_fails_it_at_max_attempts(database):
    job_id = enqueue(database, "evaluate", max_attempts=2)
    first = queue.claim(database, "w1", lease_seconds=0.05)
    time.sleep(0.1)
    second = queue.claim(database, "w2", lease_seconds=0.05)  # re-queued, then claimed again
    assert (second.job_id, second.attempt) == (job_id, 2)
    assert second.token != first.token
    time.sleep(0.1)
    assert queue.claim(database, "w3", lease_seconds=30) is None
    failed = job(database, job_id)
    assert failed.state == "failed"
    assert "worker w2 stopped renewing its lease" in failed.error
    assert "attempt 2 of 2" in failed.error


def test_a_worker_that_lost_its_lease_cannot_touch_the_job(database):
    job_id = enqueue(database, "evaluate")
    stale = queue.claim(database, "w1", lease_seconds=0.05)
    time.sleep(0.1)
    fresh = queue.claim(database, "w2", lease_seconds=30)
    with pytest.raises(queue.LeaseLost):
        queue.heartbeat(database, stale, lease_seconds=30)
    with pytest.raises(queue.LeaseLost):
        queue.complete(database, stale, {"from": "the stale worker"})
    queue.heartbeat(database, fresh, lease_seconds=30)
    queue.complete(database, fresh, {"from": "w2"})
    done = job(database, job_id)
    assert (done.state, done.result) == ("succeeded", {"from": "w2"})


def test_cancel_a_queued_job_at_once_a_running_one_by_flag(database):
    queued = enqueue(database, "evaluate")
    running = enqueue(database, "train_aog_lstm")
    held = queue.claim(database, "w1", lease_seconds=30, kinds=["train_aog_lstm"])
    with database.transaction() as session:
        assert queue.cancel(session, queued).state == "cancelled"
        assert queue.cancel(session, running).state == "running"
    assert queue.claim(database, "w2", lease_seconds=30) is None  # nothing left to run
    assert queue.heartbeat(database, held, lease_seconds=30).cancel_requested
    queue.mark_cancelled(database, held)
    with database.transaction() as session, pytest.raises(queue.JobConflict, match="already ended"):
        queue.cancel(session, running)
    with database.transaction() as session, pytest.raises(queue.JobNotFound):
        queue.cancel(session, 999)


def test_list_jobs_filters_and_counts(database):
    for _ in range(3):
        enqueue(database, "evaluate", allow_parallel=True)
    enqueue(database, "train_aog_lstm")
    with database.transaction(readonly=True) as session:
        jobs, total = queue.list_jobs(session, kind="evaluate", limit=2)
        assert (len(jobs), total) == (2, 3)
        assert jobs[0].id > jobs[1].id  # newest first
        with pytest.raises(ValueError, match="unknown job state 'done'"):
            queue.list_jobs(session, state="done")
