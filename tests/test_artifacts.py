"""The shared artifact store, on SQLite and PostgreSQL: checkpoints and scene images live in
the database; a data directory is only a cache that is checked and refilled; a lost lease
registers nothing; unreferenced bytes go after the grace period; old installations migrate.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import sqlalchemy as sa
from api_helpers import api_client, make_settings, prepare_database, register_model
from factories import make_dataset
from sqlalchemy import func, select
from test_registry import other_model, save

from app import registry
from app.config import Settings
from app.db import Database, get_database
from app.jobs import queue
from app.jobs.context import JobContext
from app.model_cache import ModelCache
from app.models import Blob, Job, ModelVersion, Scene
from app.storage import blobs
from app.storage.artifact_migration import migrate_artifacts

PNG_SIZE = (32, 24)


def png(color: tuple[int, int, int]) -> bytes:
    import io

    from PIL import Image

    out = io.BytesIO()
    Image.new("RGB", PNG_SIZE, color).save(out, format="PNG")
    return out.getvalue()


def elsewhere(settings: Settings, tmp_path: Path, name: str = "other-machine") -> Settings:
    """The same database seen from another machine: its own, empty data directory."""
    return settings.model_copy(update={"data_dir": (tmp_path / name).resolve()})


def blob_count(database: Database) -> int:
    with database.transaction(readonly=True) as session:
        return session.scalar(select(func.count()).select_from(Blob))


# Checkpoints -----------------------------------------------------------------------------


def test_another_data_directory_loads_the_model_from_the_store(
    settings, database, domain, tmp_path
):
    version = save(database, settings, other_model(1))
    other = elsewhere(settings, tmp_path)
    cache = ModelCache(database, other, domain)
    cache.refresh()
    assert cache.get("aog_lstm").version == version.version
    cached = other.data_dir / version.checkpoint
    assert blobs.sha256_file(cached) == version.checksum  # filled from the store

    cached.write_bytes(b"a damaged cache")  # a bad disk on that machine
    fresh = ModelCache(database, other, domain)
    fresh.refresh()
    assert fresh.status()["aog_lstm"] == {"version": version.version, "error": None}
    assert blobs.sha256_file(cached) == version.checksum  # repaired from the store


def test_identical_checkpoints_are_stored_once(settings, database, domain):
    first = save(database, settings, other_model(1))
    second = save(database, settings, other_model(1))
    assert first.checksum == second.checksum and first.version != second.version
    assert blob_count(database) == 1


class LosesItsLeaseAfterTraining(JobContext):
    """A real job context whose lease ends right after the last epoch was reported: the
    heartbeat has not noticed yet, another worker has already claimed the job again."""

    def __init__(self, database: Database, settings: Settings, held: queue.Claim) -> None:
        super().__init__(database, settings, held)
        self.taken_over: queue.Claim | None = None

    def callbacks(self, stage: str):  # type: ignore[no-untyped-def]
        inner = super().callbacks(stage)
        ctx = self

        class Callbacks:
            def on_epoch(self, epoch: int, total: int, loss: float, metrics: dict) -> None:
                inner.on_epoch(epoch, total, loss, metrics)
                if epoch == total and ctx.taken_over is None:
                    with ctx.database.transaction() as session:
                        session.execute(
                            sa.update(Job)
                            .where(Job.id == ctx.job_id)
                            .values(lease_expires_at=blobs.utcnow().replace(year=2000))
                        )
                    ctx.taken_over = queue.claim(ctx.database, "worker-b", lease_seconds=30)

            def should_stop(self) -> bool:
                return inner.should_stop()

        return Callbacks()


def test_a_worker_whose_lease_ended_registers_no_model(settings, database, domain):
    from app.jobs import train_aog_lstm

    with database.transaction() as session:
        make_dataset(session, domain, per_task=2, val_per_task=1, pool_per_task=0)
        queue.enqueue(session, "train_aog_lstm", {"config": {"hidden": 8, "epochs": 1}})
    held = queue.claim(database, "worker-a", lease_seconds=30)
    ctx = LosesItsLeaseAfterTraining(database, settings, held)
    params = train_aog_lstm.Params.model_validate(held.params)
    with pytest.raises(queue.LeaseLost):
        train_aog_lstm.run(ctx, params)
    assert ctx.taken_over is not None and ctx.taken_over.job_id == held.job_id
    with database.transaction(readonly=True) as session:
        assert session.scalars(select(ModelVersion)).all() == []
        assert registry.active_version(session, "aog_lstm") is None
    assert blob_count(database) == 0  # the bytes rolled back with the row

    # The worker that holds the lease now registers its version: version 1, active.
    result = train_aog_lstm.run(JobContext(database, settings, ctx.taken_over), params)
    assert result["model"]["version"] == 1 and result["active"] is True


def test_a_version_row_never_exists_without_its_bytes(settings, database, domain):
    """A failure between the bytes and the row (here: the job's lease check) leaves neither."""
    with database.transaction() as session:
        queue.enqueue(session, "train_aog_lstm", {})
    held = queue.claim(database, "w", lease_seconds=30)
    with database.transaction() as session:  # the job ended meanwhile (an admin, a takeover)
        session.execute(sa.update(Job).values(state="failed", lease_token=None))
    with pytest.raises(queue.LeaseLost):
        save(database, settings, other_model(4), lease=held)
    with database.transaction(readonly=True) as session:
        versions = session.scalars(select(ModelVersion)).all()
        stored = {b for b in session.scalars(select(Blob.sha256))}
    assert versions == [] and stored == set()
    # Every version that does exist has its bytes in the store.
    kept = save(database, settings, other_model(5))
    with database.transaction(readonly=True) as session:
        assert blobs.read(session, kept.checksum)


# Scene images ----------------------------------------------------------------------------


def test_an_image_uploaded_through_one_server_shows_through_another(tmp_path) -> None:
    first = make_settings(tmp_path / "machine-a")
    second = make_settings(
        tmp_path / "machine-b", database_url=first.database_url
    )  # one database, two data directories
    image = png((10, 200, 30))
    with api_client(first) as client:
        created = client.post(
            "/api/scenes/upload",
            files={"image": ("kitchen.png", image, "image/png")},
            data={"split": "pool"},
        )
        assert created.status_code == 201, created.text
        url = created.json()["image_url"]
        served_a = client.get(url)
    with api_client(second) as client:
        served_b = client.get(url)
    assert served_b.status_code == 200, served_b.text
    assert served_b.content == served_a.content
    assert served_b.headers["content-type"] == "image/png"
    assert any((tmp_path / "machine-b" / "images").iterdir())  # now cached there too


def test_a_damaged_cached_image_is_served_from_the_store(tmp_path) -> None:
    settings = make_settings(tmp_path / "var")
    with api_client(settings) as client:
        created = client.post(
            "/api/scenes/upload", files={"image": ("a.png", png((1, 2, 3)), "image/png")}
        ).json()
        original = client.get(created["image_url"]).content
    (cached,) = (settings.data_dir / "images").glob("*.png")
    cached.write_bytes(b"\x89PNG damaged")
    blobs._verified.clear()  # what a new process starts with
    with api_client(settings) as client:
        again = client.get(created["image_url"])
    assert again.status_code == 200 and again.content == original


def test_imported_images_are_in_the_store(settings, database, domain, tmp_path):
    import json

    from app.storage.transfer import import_jsonl_file

    folder = tmp_path / "export"
    (folder / "images").mkdir(parents=True)
    (folder / "images" / "one.png").write_bytes(png((200, 0, 0)))
    row = {
        "id": "s-1",
        "split": "pool",
        "task": None,
        "scene": {"objects": [{"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12]}]},
        "image": "images/one.png",
    }
    (folder / "rows.jsonl").write_text(json.dumps(row) + "\n")
    report = import_jsonl_file(database, settings, folder / "rows.jsonl")
    assert report.created == 1, report
    with database.transaction(readonly=True) as session:
        scene = session.scalars(select(Scene)).one()
        key = blobs.image_key(scene.image)
        assert key is not None and blobs.read(session, key)


# Garbage collection ----------------------------------------------------------------------


def test_unreferenced_bytes_go_after_the_grace_period_and_referenced_ones_stay(
    settings, database, domain
):
    from app.storage.deletions import delete_scene
    from app.storage.scenes import create_scene

    kept_model = save(database, settings, other_model(1))
    with database.transaction() as session:
        kept_image = blobs.put(session, png((1, 1, 1)), kind="image")
        create_scene(session, domain, objects=[], image=f"images/{kept_image}.png")
        deleted_image = blobs.put(session, png((2, 2, 2)), kind="image")
        doomed = create_scene(session, domain, objects=[], image=f"images/{deleted_image}.png")
        replaced = blobs.put(session, png((4, 4, 4)), kind="image")
        edited = create_scene(session, domain, objects=[], image=f"images/{replaced}.png")
    with database.transaction() as session:
        delete_scene(session, doomed.id, expected_version=doomed.version, by="test")
        # A re-import with another image for the scene: the old bytes are referred to no more.
        session.get(Scene, edited.id).image = f"images/{kept_image}.png"
    # Within the grace period nothing goes: a writer may be about to refer to it again.
    assert blobs.collect_garbage(database, grace_seconds=3600).deleted == 0
    collected = blobs.collect_garbage(database, grace_seconds=0)
    assert collected.deleted == 1 and collected.bytes_freed == len(png((4, 4, 4)))
    with database.transaction(readonly=True) as session:
        stored = set(session.scalars(select(Blob.sha256)))
    # The deleted scene's image stays with its deletion record (it can be re-created).
    assert stored == {kept_model.checksum, kept_image, deleted_image}


def test_a_blob_touched_again_survives_collection(settings, database, domain):
    with database.transaction() as session:
        sha = blobs.put(session, png((3, 3, 3)), kind="image")
    old = blobs.utcnow().replace(year=2000)
    with database.transaction() as session:
        session.execute(sa.update(Blob).values(touched_at=old))
        blobs.put(session, png((3, 3, 3)), kind="image")  # a new upload of the same bytes
    cutoff_grace = (blobs.utcnow() - old).total_seconds() / 2
    assert blobs.collect_garbage(database, grace_seconds=cutoff_grace).deleted == 0
    with database.transaction(readonly=True) as session:
        assert blobs.exists(session, sha)


# Existing installations ------------------------------------------------------------------


def test_migrate_artifacts_moves_local_files_once_and_reports_them(settings, database, domain):
    from app.storage.scenes import create_scene

    version = save(database, settings, other_model(1))
    image = png((9, 9, 9))
    (settings.images_dir).mkdir(parents=True, exist_ok=True)
    sha = blobs.sha256_bytes(image)
    (settings.images_dir / f"{sha}.png").write_bytes(image)
    with database.transaction() as session:
        create_scene(session, domain, objects=[], image=f"images/{sha}.png")
        # As an installation from before the store: the bytes only in the data directory.
        session.execute(sa.delete(Blob))
    first = migrate_artifacts(database, settings)
    assert (first.checkpoints.moved, first.images.moved) == (1, 1)
    assert first.images.moved_bytes == len(image) and first.checkpoints.problems == []
    again = migrate_artifacts(database, settings)
    assert (again.checkpoints.moved, again.images.moved) == (0, 0)
    assert (again.checkpoints.already_stored, again.images.already_stored) == (1, 1)
    with database.transaction(readonly=True) as session:
        assert blobs.read(session, version.checksum) and blobs.read(session, sha) == image


def test_migrate_artifacts_reports_what_this_machine_cannot_supply(
    settings, database, domain, tmp_path
):
    version = save(database, settings, other_model(1))
    with database.transaction() as session:
        session.execute(sa.delete(Blob))
    report = migrate_artifacts(database, elsewhere(settings, tmp_path))
    assert report.checkpoints.moved == 0
    assert report.checkpoints.problems == [
        f"aog_lstm v{version.version}: {version.checkpoint} is not in this data directory"
    ]
    damaged = settings.data_dir / version.checkpoint
    damaged.write_bytes(b"not the checkpoint")
    report = migrate_artifacts(database, settings)
    assert "does not match its sha256" in report.checkpoints.problems[0]
    assert blob_count(database) == 0  # never stored under the wrong key


def test_migrate_artifacts_command(tmp_path, capsys) -> None:
    from app.cli import main

    settings = make_settings(tmp_path / "var")
    prepare_database(settings)
    register_model(settings, "action_lstm")
    with get_database(settings).transaction() as session:
        session.execute(sa.delete(Blob))
    env = {"AOGPLAN_DATA_DIR": str(settings.data_dir), "AOGPLAN_ENVIRONMENT": "test"}
    with pytest.MonkeyPatch.context() as patch:
        for key, value in env.items():
            patch.setenv(key, value)
        from app.config import get_settings

        get_settings.cache_clear()
        try:
            assert main(["db", "migrate-artifacts"]) == 0
            first = capsys.readouterr().out
            assert main(["db", "migrate-artifacts"]) == 0
            second = capsys.readouterr().out
        finally:
            get_settings.cache_clear()
    assert "checkpoints: moved 1 (" in first and "images: moved 0" in first
    assert "checkpoints: moved 0 (0 bytes), already in the store 1" in second


def test_backup_and_restore_carry_the_stored_checkpoints(tmp_path) -> None:
    from app.cli.backup import backup, restore
    from app.storage.domain import current_domain

    settings = make_settings(tmp_path / "original")
    prepare_database(settings)
    version = register_model(settings, "action_lstm")
    manifest = backup(settings, tmp_path / "bk")
    assert not any(name.startswith("data/models/") for name in manifest["files"])
    target = make_settings(tmp_path / "restored")  # a new machine: an empty data directory
    restore(target, tmp_path / "bk")
    database = get_database(target)
    with database.transaction(readonly=True) as session:
        domain = current_domain(session)
    cache = ModelCache(database, target, domain)
    cache.refresh()
    assert cache.status()["action_lstm"] == {"version": version, "error": None}
