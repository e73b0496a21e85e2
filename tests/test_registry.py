"""The model registry: versions, one active per kind, activate / roll back, crash safety, and
the serving cache that swaps models without a restart."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
import sqlalchemy as sa
from sqlalchemy import select

from app import registry
from app.config import Settings
from app.db import Database
from app.model_cache import ModelCache
from app.models import ModelVersion
from app.storage.errors import Conflict, InvalidInput

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def tiny_model():  # type: ignore[no-untyped-def]
    """An untrained AOG-LSTM: the registry does not care how good a model is."""
    from ml.household import load_household
    from ml.models import build_model
    from ml.models.config import AOGLSTMConfig

    config = AOGLSTMConfig(hidden=8, feature_hidden=8, scorer_hidden=8)
    return build_model("aog_lstm_ours", config, load_household(), seed=0)


def other_model(seed: int):  # type: ignore[no-untyped-def]
    from ml.household import load_household
    from ml.models import build_model
    from ml.models.config import AOGLSTMConfig

    config = AOGLSTMConfig(hidden=8, feature_hidden=8, scorer_hidden=8)
    return build_model("aog_lstm_ours", config, load_household(), seed=seed)


def save(database: Database, settings: Settings, model, *, activate: bool = True, **kw):  # type: ignore[no-untyped-def]
    from ml.household import load_household

    return registry.save_model(
        database,
        settings,
        kind="aog_lstm",
        model=model,
        domain=load_household(),
        config={"hidden": 8},
        data_ids={"annotations": [1, 2, 3]},
        metrics={"val": {"sequence_accuracy": 0.5}},
        activate=activate,
        **kw,
    )


def active(database: Database, kind: str = "aog_lstm") -> int | None:
    with database.transaction(readonly=True) as session:
        row = registry.active_version(session, kind)
        return row.version if row else None


def test_versions_are_numbered_and_one_is_active(settings, database, tiny_model):
    first = save(database, settings, tiny_model)
    second = save(database, settings, tiny_model)
    third = save(database, settings, tiny_model, activate=False)
    assert [first.version, second.version, third.version] == [1, 2, 3]
    assert active(database) == 2
    path = settings.data_dir / second.checkpoint
    assert path.is_file() and registry.sha256_of(path) == second.checksum
    assert second.size_bytes == path.stat().st_size
    with database.transaction(readonly=True) as session:
        public = registry.version_public(registry.get_version(session, "aog_lstm", 1))
    assert public["data_ids"] == {"annotations": 3}  # counts, not thousands of ids
    assert public["metrics"] == {"val": {"sequence_accuracy": 0.5}}


def test_activate_and_roll_back(settings, database, tiny_model):
    for _ in range(3):
        save(database, settings, tiny_model)
    with database.transaction() as session:
        registry.activate(session, settings, "aog_lstm", 1)
    assert active(database) == 1
    with database.transaction() as session:
        assert registry.roll_back(session, settings, "aog_lstm").version == 3
    with database.transaction() as session:
        assert registry.roll_back(session, settings, "aog_lstm").version == 1


def test_roll_back_without_an_earlier_version_is_a_conflict(settings, database, tiny_model):
    save(database, settings, tiny_model)
    with database.transaction() as session, pytest.raises(Conflict, match="no earlier active"):
        registry.roll_back(session, settings, "aog_lstm")
    with database.transaction() as session, pytest.raises(InvalidInput, match="allowed: aog_lstm"):
        registry.active_version(session, "gpt")


def test_the_database_refuses_two_active_versions_of_a_kind(settings, database, tiny_model):
    save(database, settings, tiny_model)
    save(database, settings, tiny_model, activate=False)
    with pytest.raises(sa.exc.IntegrityError):
        with database.transaction() as session:
            session.execute(sa.update(ModelVersion).values(active=True))


def _corrupt_stored(database: Database, checksum: str) -> None:
    from app.models import Blob

    with database.transaction() as session:
        session.execute(sa.update(Blob).where(Blob.sha256 == checksum).values(data=b"garbage"))


def test_activation_refuses_a_missing_or_damaged_checkpoint(settings, database, tiny_model):
    from app.models import Blob

    good = save(database, settings, tiny_model)
    # Other weights: the store keeps identical checkpoints once, and these must differ.
    damaged = save(database, settings, other_model(1), activate=False)
    missing = save(database, settings, other_model(2), activate=False)
    # The shared store is what counts; the local files are only this machine's cache.
    _corrupt_stored(database, damaged.checksum)
    with database.transaction() as session:
        session.execute(sa.delete(Blob).where(Blob.sha256 == missing.checksum))
    (settings.data_dir / missing.checkpoint).unlink()
    with database.transaction() as session, pytest.raises(Conflict, match="checksum"):
        registry.activate(session, settings, "aog_lstm", damaged.version)
    with database.transaction() as session, pytest.raises(Conflict, match="is missing"):
        registry.activate(session, settings, "aog_lstm", missing.version)
    assert active(database) == good.version


CRASH_SCRIPT = textwrap.dedent(
    """
    import os, signal, sys
    from app.config import Settings
    from app.db import Database
    from app import registry
    from ml.household import load_household
    from ml.models.config import AOGLSTMConfig
    from ml.models import build_model

    settings = Settings(data_dir=sys.argv[1], database_url=sys.argv[2], environment="test")
    config = AOGLSTMConfig(hidden=8, feature_hidden=8, scorer_hidden=8)
    model = build_model("aog_lstm_ours", config, load_household())
    def die(path):
        print(path, flush=True)
        os.kill(os.getpid(), signal.SIGKILL)   # the checkpoint is on disk, its row is not
    registry.save_model(Database(settings.database_url), settings, kind="aog_lstm", model=model,
                        domain=load_household(), config={}, data_ids={}, metrics={},
                        activate=True, before_record=die)
    """
)


@pytest.mark.slow
def test_a_crash_between_checkpoint_and_record_leaves_the_registry_consistent(
    settings, database, tiny_model
):
    served = save(database, settings, tiny_model)
    # An interrupted write of another file: what save_checkpoint's temp name looks like.
    partial = settings.models_dir / "aog_lstm" / ".aog_lstm-x.pt.abc123.tmp"
    partial.write_bytes(b"half a checkpoint")
    process = subprocess.run(
        [sys.executable, "-c", CRASH_SCRIPT, str(settings.data_dir), settings.database_url],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert process.returncode == -9, process.stderr
    orphan = Path(process.stdout.strip())
    assert orphan.is_file()  # written, never recorded

    with database.transaction(readonly=True) as session:
        rows = list(session.scalars(select(ModelVersion)))
    assert [(r.version, r.active) for r in rows] == [(1, True)]  # the crash changed nothing
    for row in rows:  # every version the registry knows is whole
        assert registry.sha256_of(settings.data_dir / row.checkpoint) == row.checksum

    removed = registry.clean_stray_files(database, settings, min_age_s=0)  # what start-up runs
    assert sorted(removed) == sorted([orphan, partial])
    assert not orphan.exists() and not partial.exists()
    assert (settings.data_dir / served.checkpoint).is_file()


def test_cleanup_spares_young_files_another_worker_may_be_writing(settings, database, tiny_model):
    save(database, settings, tiny_model)
    young = settings.models_dir / "aog_lstm" / ".in-progress.tmp"
    young.write_bytes(b"...")
    assert registry.clean_stray_files(database, settings, min_age_s=60) == []
    assert young.exists()


# The serving cache -----------------------------------------------------------------------


def test_model_cache_loads_the_active_version_and_follows_activation(
    settings, database, tiny_model
):
    from ml.household import load_household

    cache = ModelCache(database, settings, load_household())
    assert cache.get("aog_lstm") is None
    assert cache.refresh() == {}  # nothing active yet: nothing loaded, no error
    save(database, settings, tiny_model)
    cache.refresh()
    first = cache.get("aog_lstm")
    assert first.version == 1
    assert type(first.model).__name__ == type(tiny_model).__name__
    save(database, settings, tiny_model)
    cache.refresh()
    assert cache.get("aog_lstm").version == 2
    assert cache.status()["aog_lstm"] == {"version": 2, "error": None}


def test_model_cache_serves_the_old_model_until_the_new_one_has_loaded(
    settings, database, tiny_model
):
    from ml.household import load_household

    gate = threading.Event()
    loading = threading.Event()

    def slow_loader(settings_, row, domain):  # type: ignore[no-untyped-def]
        if row.version == 2:
            loading.set()
            gate.wait(30)
        return registry.load_version_file(settings_, row, domain)

    cache = ModelCache(database, settings, load_household(), loader=slow_loader)
    save(database, settings, tiny_model)
    cache.refresh()
    save(database, settings, tiny_model)
    refresher = threading.Thread(target=cache.refresh)
    refresher.start()
    assert loading.wait(30)
    assert cache.get("aog_lstm").version == 1  # mid-load: requests still get v1
    gate.set()
    refresher.join(30)
    assert cache.get("aog_lstm").version == 2


def test_model_cache_keeps_serving_when_a_new_version_fails_to_load(settings, database, tiny_model):
    from ml.household import load_household

    cache = ModelCache(database, settings, load_household())
    save(database, settings, tiny_model)
    cache.refresh()
    broken = save(database, settings, other_model(3), activate=False)
    (settings.data_dir / broken.checkpoint).write_bytes(b"not a checkpoint")
    _corrupt_stored(database, broken.checksum)  # no good copy anywhere
    with database.transaction() as session:
        # Activated behind the registry's back (a bad disk, a hand edit): the cache must cope.
        session.execute(sa.update(ModelVersion).values(active=False))
        session.flush()
        session.execute(
            sa.update(ModelVersion).where(ModelVersion.id == broken.id).values(active=True)
        )
    cache.refresh()
    assert cache.get("aog_lstm").version == 1
    assert "v2 did not load" in cache.status()["aog_lstm"]["error"]


def test_model_cache_poller_picks_up_an_activation_from_another_process(
    settings, database, tiny_model
):
    from ml.household import load_household

    save(database, settings, tiny_model)
    save(database, settings, tiny_model)
    polling = settings.model_copy(update={"model_poll_seconds": 0.1})
    cache = ModelCache(database, polling, load_household())
    cache.refresh()
    cache.start()
    try:
        other = Database(settings.database_url)  # as if another process activated it
        with other.transaction() as session:
            registry.activate(session, settings, "aog_lstm", 1)
        other.dispose()
        for _ in range(100):
            if cache.get("aog_lstm").version == 1:
                break
            threading.Event().wait(0.05)
        assert cache.get("aog_lstm").version == 1
    finally:
        cache.stop()
