"""The engine: SQLite pragmas, write transactions that take the lock up front, PostgreSQL."""

from __future__ import annotations

import threading

import pytest
import sqlalchemy as sa

from app.config import Settings
from app.db import Database, make_engine
from app.models import Job


def test_sqlite_pragmas(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'x.db'}", busy_timeout_ms=12_345)
    with db.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA busy_timeout").scalar() == 12_345
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
    db.dispose()


def test_write_sessions_begin_immediate_and_read_sessions_do_not(tmp_path):
    db = Database(f"sqlite:///{tmp_path / 'x.db'}", busy_timeout_ms=200)
    with db.engine.begin() as conn:
        conn.exec_driver_sql("CREATE TABLE t (x INTEGER)")
    writer = db.session()
    writer.execute(sa.text("SELECT 1"))  # a write session holds the write lock from here
    other = db.session()
    with pytest.raises(sa.exc.OperationalError, match="locked"):
        # Proof that the first session's BEGIN took the lock: a second writer cannot start.
        other.execute(sa.text("SELECT 1"))
    other.rollback()
    reader = db.session(readonly=True)
    assert reader.execute(sa.text("SELECT count(*) FROM t")).scalar() == 0  # never blocked
    reader.rollback()
    writer.rollback()
    for s in (writer, other, reader):
        s.close()
    db.dispose()


def test_concurrent_writers_never_see_database_is_locked(database: Database):
    """Eight threads doing read-then-write transactions at once: every one of them commits.

    A deferred SQLite transaction that reads and then writes fails at once with "database is
    locked" when another writer got in between; BEGIN IMMEDIATE makes them queue instead.
    """
    errors: list[BaseException] = []
    n_threads, per_thread = 8, 25

    def work(k: int) -> None:
        try:
            for i in range(per_thread):
                with database.transaction() as s:
                    count = s.scalar(sa.select(sa.func.count()).select_from(Job))
                    s.add(Job(kind="evaluate", params={"k": k, "i": i, "seen": count}))
        except BaseException as exc:  # the test reports whatever went wrong
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    with database.transaction(readonly=True) as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Job)) == n_threads * per_thread


def test_transaction_rolls_back_on_error(database: Database):
    with pytest.raises(RuntimeError):
        with database.transaction() as s:
            s.add(Job(kind="evaluate", params={}))
            s.flush()
            raise RuntimeError("boom")
    with database.transaction(readonly=True) as s:
        assert s.scalar(sa.select(sa.func.count()).select_from(Job)) == 0


def test_unsupported_backend_is_a_clear_error():
    with pytest.raises(ValueError, match="unsupported backend 'mysql'"):
        make_engine("mysql://u@h/db")


def test_settings_defaults_and_validation(tmp_path):
    s = Settings(data_dir=tmp_path, _env_file=None)
    assert s.database_url == f"sqlite:///{tmp_path.resolve() / 'aogplan.db'}"
    # POST /plan needs a key unless the demo (`aogplan serve --demo`) turns it off.
    assert s.plan_requires_key is True
    assert Settings(data_dir=tmp_path, plan_requires_key=False).plan_requires_key is False
    production = Settings(data_dir=tmp_path, environment="production", secret_key="k9" * 24)
    assert production.plan_requires_key is True
    with pytest.raises(ValueError, match="job_heartbeat_seconds"):
        Settings(job_lease_seconds=5, job_heartbeat_seconds=5)


def test_settings_come_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("AOGPLAN_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("AOGPLAN_PLAN_BATCH_MAX_SIZE", "16")
    monkeypatch.setenv("AOGPLAN_WORKER_IN_PROCESS", "false")
    s = Settings()
    assert (s.data_dir, s.plan_batch_max_size, s.worker_in_process) == (tmp_path, 16, False)


def test_every_setting_and_job_kind_is_documented():
    from pathlib import Path

    from app.jobs import JOB_KINDS

    text = (Path(__file__).resolve().parent.parent / "docs" / "service.md").read_text()
    missing = [name for name in Settings.model_fields if f"`{name}`" not in text]
    missing += [kind for kind in JOB_KINDS if f"`{kind}`" not in text]
    assert missing == [], f"document these in docs/service.md: {missing}"
