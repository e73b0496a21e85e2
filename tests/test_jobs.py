"""The job queue and its workers, on SQLite and PostgreSQL: claims, leases, cancel, crashes.

The worker tests run the real training jobs on a tiny model and a tiny data set.
"""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from factories import make_dataset
from sqlalchemy import select

from app.config import Settings
from app.db import Database
from app.jobs import queue
from app.jobs.worker import Worker
from app.models import Job, JobLog, ModelVersion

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
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout}s waiting for {what}")


@pytest.fixture
def dataset(database: Database, domain) -> Database:  # type: ignore[no-untyped-def]
    with database.transaction() as session:
        make_dataset(session, domain)
    return database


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


# Workers running the real jobs -----------------------------------------------------------


def test_worker_trains_and_registers_a_model_with_progress_and_log(settings, dataset):
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 6}})
    assert Worker(settings, database=dataset).run_once()
    done = job(dataset, job_id)
    assert done.state == "succeeded", done.error
    assert done.result["model"]["kind"] == "aog_lstm"
    assert done.result["train_samples"] == 24
    assert done.progress["step"] == done.progress["total"] == 6
    assert [p["step"] for p in done.progress["history"]] == [1, 2, 3, 4, 5, 6]
    assert all(isinstance(p["loss"], float) for p in done.progress["history"])
    assert done.started_at <= done.finished_at
    with dataset.transaction(readonly=True) as session:
        version = session.scalars(select(ModelVersion)).one()
    assert (version.kind, version.version, version.active, version.job_id) == (
        "aog_lstm",
        1,
        True,
        job_id,
    )
    assert len(version.data_ids["annotations"]) == 24
    assert (settings.data_dir / version.checkpoint).is_file()
    assert any("registered aog_lstm v1 (active)" in line for line in logs(dataset, job_id))


def test_paced_epochs_make_a_watched_job_last_and_are_refused_outside_tests(settings, dataset):
    """job_min_epoch_seconds: each epoch's progress point is at least that far from the last."""
    paced = settings.model_copy(update={"job_min_epoch_seconds": 0.2})
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 4}})
    assert Worker(paced, database=dataset).run_once()
    done = job(dataset, job_id)
    assert done.state == "succeeded", done.error
    elapsed = [p["elapsed_s"] for p in done.progress["history"]]
    assert all(b - a >= 0.19 for a, b in zip(elapsed, elapsed[1:], strict=False)), elapsed
    with pytest.raises(ValueError, match="allowed only with environment=test"):
        Settings(environment="development", data_dir=settings.data_dir, job_min_epoch_seconds=1)


def test_a_job_without_data_fails_with_the_reason(settings, database, domain):
    job_id = enqueue(database, "train_aog_lstm")
    Worker(settings, database=database).run_once()
    failed = job(database, job_id)
    assert failed.state == "failed"
    assert "no annotations to train the AOG-LSTM on" in failed.error


def _run_in_thread(worker: Worker) -> threading.Thread:
    thread = threading.Thread(target=worker.run_forever, kwargs={"max_jobs": 1}, daemon=True)
    thread.start()
    return thread


def _started_training(database: Database, job_id: int):  # type: ignore[no-untyped-def]
    return lambda: job(database, job_id).progress.get("step", 0) >= 2


def test_cancel_stops_a_running_training_between_epochs(settings, dataset):
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 5000}})
    thread = _run_in_thread(Worker(settings, database=dataset))
    wait_for(_started_training(dataset, job_id), 60, "training to start")
    with dataset.transaction() as session:
        queue.cancel(session, job_id)
    thread.join(timeout=30)
    assert not thread.is_alive()
    cancelled = job(dataset, job_id)
    assert cancelled.state == "cancelled"
    assert cancelled.progress["step"] < 5000
    with dataset.transaction(readonly=True) as session:
        assert session.scalars(select(ModelVersion)).first() is None


def test_a_stopping_worker_hands_its_job_back_to_the_queue(settings, dataset):
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 5000}})
    worker = Worker(settings, database=dataset)
    thread = _run_in_thread(worker)
    wait_for(_started_training(dataset, job_id), 60, "training to start")
    worker.stop()
    thread.join(timeout=30)
    released = job(dataset, job_id)
    assert (released.state, released.attempts) == ("queued", 0)
    assert any("released: worker shutting down" in line for line in logs(dataset, job_id))


# Real worker processes -------------------------------------------------------------------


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


@pytest.mark.slow
def test_a_job_survives_its_worker_being_killed(settings, dataset):
    """SIGKILL a real `aogplan worker` mid-training: the lease expires, another worker re-runs
    the job and it completes; the dead attempt left no model version behind."""
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 40}})
    # A short lease: the rescuer must see it expire once the worker is dead.
    worker = WorkerProcess(settings, lease_seconds=2.0).ready()
    try:
        wait_for(_started_training(dataset, job_id), 60, "training to start")
    finally:
        worker.kill()
    killed = job(dataset, job_id)
    assert killed.state == "running" and killed.attempts == 1  # nobody knows it died yet

    rescuer = Worker(settings.model_copy(update={"job_lease_seconds": 2.0}), database=dataset)
    thread = _run_in_thread(rescuer)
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
    thread = _run_in_thread(Worker(short, database=dataset))
    wait_for(_started_training(dataset, job_id), 60, "training to start")
    time.sleep(6.0)  # past the lease it was first given
    assert queue.claim(dataset, "intruder", lease_seconds=1) is None
    current = job(dataset, job_id)
    assert (current.state, current.attempts) == ("running", 1)
    assert current.lease_expires_at > dt.datetime.now(dt.UTC)
    with dataset.transaction() as session:
        queue.cancel(session, job_id)
    thread.join(timeout=30)


# The CLI ---------------------------------------------------------------------------------


def test_parse_params_nests_dotted_keys_and_reads_json_values():
    from app.cli.jobs import parse_params

    assert parse_params(["seed=3", "config.epochs=5", "config.lr=0.1", 'tasks=["a"]', "x=hi"]) == {
        "seed": 3,
        "config": {"epochs": 5, "lr": 0.1},
        "tasks": ["a"],
        "x": "hi",
    }
    with pytest.raises(ValueError, match="expected KEY=VALUE"):
        parse_params(["seed"])


@pytest.fixture
def cli_settings(settings, dataset, monkeypatch):  # type: ignore[no-untyped-def]
    from app.config import get_settings

    monkeypatch.setenv("AOGPLAN_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("AOGPLAN_DATABASE_URL", settings.database_url)
    get_settings.cache_clear()
    yield settings
    get_settings.cache_clear()


def test_cli_runs_a_job_with_a_progress_bar_and_lists_jobs_and_models(cli_settings, capsys):
    from app.cli import main

    config = [f"--param=config.{k}={v}" for k, v in {**TINY_AOG, "epochs": 4}.items()]
    assert main(["jobs", "run", "train_aog_lstm", "--local", *config]) == 0
    out = capsys.readouterr().out
    assert "job 1 (train_aog_lstm) queued" in out
    assert "[" + "#" * 30 + "] 4/4  train_aog_lstm  loss" in out  # the finished bar
    assert "job 1: succeeded" in out and "model: aog_lstm v1" in out

    assert main(["jobs", "list"]) == 0
    listing = capsys.readouterr().out
    assert "train_aog_lstm  succeeded  4/4" in listing and "1 of 1 job(s)" in listing
    assert main(["models", "list"]) == 0
    assert "aog_lstm  1        *" in capsys.readouterr().out
    assert main(["models", "activate", "aog_lstm", "7"]) == 1
    assert "no aog_lstm version 7" in capsys.readouterr().err
    assert main(["jobs", "run", "evaluate", "--param", "split=nope"]) == 1
    assert "split: Input should be" in capsys.readouterr().err
    assert main(["jobs", "show", "1"]) == 0
    assert "registered aog_lstm v1 (active)" in capsys.readouterr().out
    assert main(["jobs", "cancel", "1"]) == 1
    assert "already ended" in capsys.readouterr().err


TINY_ACTION = dict(hidden=16, feature_hidden=16, batch_size=8, eval_every=2, curriculum_k=2)


@pytest.mark.slow
def test_the_pipeline_resumes_after_its_finished_stages(settings, dataset):
    """A re-run of the pipeline (its first worker died after stage 1) starts at stage 2, and
    the whole method runs: generation on the pool, Action-LSTM, evaluation."""
    first = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 2}})
    Worker(settings, database=dataset).run_once()
    stage_one = job(dataset, first).result
    pipeline = enqueue(
        dataset,
        "pipeline",
        {
            "aog_config": {**TINY_AOG, "epochs": 2},
            "action_config": {**TINY_ACTION, "epochs": 4},
            "evaluate_splits": ["val", "test"],
            "committee": 1,
        },
    )
    with dataset.transaction() as session:  # what the dead attempt had saved
        session.get(Job, pipeline).result = {"stages": {"train_aog_lstm": stage_one}}
    Worker(settings, database=dataset).run_once()
    done = job(dataset, pipeline)
    assert done.state == "succeeded", done.error
    # (A set: PostgreSQL's JSONB keeps no key order.)
    assert set(done.result["stages"]) == {
        "train_aog_lstm",
        "generate_samples",
        "train_action_lstm",
        "evaluate:val",
        "evaluate:aog_lstm:val",
        "score_samples",
    }
    # The pool's pairs: its 12 scenes with their own tasks, and the tasks with no annotation
    # and no pool scene paired with the scenes holding their objects.
    with dataset.transaction(readonly=True) as session:
        from app.jobs.data import pool_pairs
        from app.storage.domain import current_domain

        pairs = pool_pairs(session, current_domain(session))
    assert len({p.scene_id for p in pairs}) == 12 and len(pairs) > 12
    assert done.result["stages"]["generate_samples"]["samples"] == len(pairs)
    assert done.result["stages"]["score_samples"]["samples"] == len(pairs)
    assert done.result["stages"]["score_samples"]["committee"] == 1
    assert set(done.result["loop"]) == {"before", "after"}
    assert done.result["loop"]["after"]["decoder"] in ("constrained", "aog")
    assert done.result["models"] == {
        "aog_lstm": stage_one["model"],
        "action_lstm": {"kind": "action_lstm", "version": 1, "id": 2},
    }
    assert 0 <= done.result["metrics"]["val"]["sequence_accuracy"] <= 1
    messages = logs(dataset, pipeline)
    assert "resuming after the finished stages: train_aog_lstm" in messages
    assert "no annotated 'test' scenes: not evaluated" in messages
    with dataset.transaction(readonly=True) as session:
        kinds = sorted((v.kind, v.version) for v in session.scalars(select(ModelVersion)))
        assert kinds == [("action_lstm", 1), ("aog_lstm", 1)]  # stage 1 was not run again
        evaluated = session.scalars(select(ModelVersion).where(ModelVersion.kind == "action_lstm"))
        assert "val" in evaluated.one().metrics
