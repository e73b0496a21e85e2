"""Workers running the real training jobs on a tiny model and data set, and the jobs CLI."""

from __future__ import annotations

import pytest
from job_helpers import TINY_AOG, enqueue, job, logs, run_in_thread, started_training, wait_for
from sqlalchemy import select

from app.config import Settings
from app.jobs import queue
from app.jobs.worker import Worker
from app.models import Job, ModelVersion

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


def test_cancel_stops_a_running_training_between_epochs(settings, dataset):
    job_id = enqueue(dataset, "train_aog_lstm", {"config": {**TINY_AOG, "epochs": 5000}})
    thread = run_in_thread(Worker(settings, database=dataset))
    wait_for(started_training(dataset, job_id), 60, "training to start")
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
    thread = run_in_thread(worker)
    wait_for(started_training(dataset, job_id), 60, "training to start")
    worker.stop()
    thread.join(timeout=30)
    released = job(dataset, job_id)
    assert (released.state, released.attempts) == ("queued", 0)
    assert any("released: worker shutting down" in line for line in logs(dataset, job_id))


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
