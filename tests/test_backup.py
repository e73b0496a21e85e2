"""`aogplan backup` / `aogplan restore`: a round trip brings back the database (scenes,
annotations, accounts, keys) and the data directory (images); a backup taken while someone
writes is consistent; a damaged or hostile backup is refused before anything is replaced."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from api_helpers import CUP_AND_POT, make_settings, prepare_database
from fastapi.testclient import TestClient
from PIL import Image
from security_helpers import add_key, add_user, login
from sqlalchemy import func, select

from app.cli.backup import backup, restore
from app.db import Database
from app.main import create_app
from app.models import Scene

CUP, POT = CUP_AND_POT["objects"]


def png() -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (20, 10), (1, 2, 3)).save(out, format="PNG")
    return out.getvalue()


@pytest.fixture
def original(tmp_path):
    settings = make_settings(tmp_path / "original")
    prepare_database(settings)
    add_user(settings, "ada", "annotator")
    key = add_key(settings, "api")
    with TestClient(create_app(settings), headers={"Authorization": f"Bearer {key}"}) as client:
        made = client.post(
            "/api/scenes/upload",
            files={"image": ("kitchen.png", png(), "image/png")},
            data={"scene": json.dumps({"objects": [CUP, POT]})},
        )
        assert made.status_code == 201, made.text
        image = client.get(made.json()["image_url"]).content
    return settings, key, made.json()["id"], image


def count_scenes(settings) -> int:
    database = Database(settings.database_url)
    try:
        with database.transaction(readonly=True) as session:
            return session.scalar(select(func.count()).select_from(Scene))
    finally:
        database.dispose()


def test_a_round_trip_brings_everything_back(original, tmp_path) -> None:
    settings, key, scene_id, image = original
    manifest = backup(settings, tmp_path / "bk")
    assert manifest["revision"] and "aogplan.db" in manifest["files"]
    # The image's bytes are in the database copy; its cached file is not copied twice.
    assert not any(name.startswith("data/images/") for name in manifest["files"])
    assert manifest["cache_files_left_out"] == 1
    assert not any(name.endswith(("-wal", "-shm")) for name in manifest["files"])
    # A new machine: an empty data directory.
    target = make_settings(tmp_path / "restored")
    restore(target, tmp_path / "bk")
    with TestClient(create_app(target), headers={"Authorization": f"Bearer {key}"}) as client:
        scene = client.get(f"/api/scenes/{scene_id}").json()
        assert [o["class"] for o in scene["objects"]] == ["cup", "pot"]
        assert client.get(scene["image_url"]).content == image
        client.headers.pop("Authorization")
        assert login(client, "ada").status_code == 303  # accounts came back too


def test_a_backup_during_writes_is_consistent(original, tmp_path) -> None:
    settings, key, _, _ = original
    stop = threading.Event()
    written = []

    def writer() -> None:
        with TestClient(create_app(settings), headers={"Authorization": f"Bearer {key}"}) as c:
            while not stop.is_set():
                response = c.post("/api/scenes", json={"objects": [CUP]})
                assert response.status_code == 201
                written.append(response.json()["id"])

    thread = threading.Thread(target=writer)
    thread.start()
    try:
        while len(written) < 5:
            threading.Event().wait(0.05)
        backup(settings, tmp_path / "bk")
    finally:
        stop.set()
        thread.join(timeout=60)
    target = make_settings(tmp_path / "restored")
    restore(target, tmp_path / "bk")
    copied = count_scenes(target)
    # One committed state: at least what was written before the backup began, no torn rows.
    assert 1 + 5 <= copied <= 1 + len(written)
    database = Database(target.database_url)
    with database.engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA integrity_check").scalar() == "ok"
    database.dispose()


def test_a_damaged_or_hostile_backup_is_refused(original, tmp_path) -> None:
    settings, _, _, _ = original
    backup(settings, tmp_path / "bk")
    target = make_settings(tmp_path / "restored")
    copy = tmp_path / "bk" / "aogplan.db"  # (it holds the images too)
    copy.write_bytes(copy.read_bytes() + b"tampered")
    with pytest.raises(ValueError, match="damaged"):
        restore(target, tmp_path / "bk")
    manifest_path = tmp_path / "bk" / "manifest.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["files"]["data/../../escape.txt"] = "0" * 64
    manifest_path.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="outside the backup"):
        restore(target, tmp_path / "bk")
    assert not Path(target.database_url.removeprefix("sqlite:///")).exists()  # nothing touched
    with pytest.raises(ValueError, match="not an empty directory"):
        backup(settings, tmp_path / "bk")


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_restore_writes_nothing_outside_the_data_directory(original, tmp_path) -> None:
    """An absolute member (`data//abs/path` passes a `..` check) and a symlinked member are
    refused, with their checksums right, before anything is replaced."""
    settings, _, _, _ = original
    backup(settings, tmp_path / "bk")
    manifest_path = tmp_path / "bk" / "manifest.json"
    clean = json.loads(manifest_path.read_text())
    target = make_settings(tmp_path / "restored")
    outside = tmp_path / "outside" / "bashrc"

    # `data/` + an absolute path: the file exists in the backup under data/<abs path>.
    member = tmp_path / "bk" / "data" / str(outside).lstrip("/")
    member.parent.mkdir(parents=True)
    member.write_text("echo owned\n")
    hostile = {**clean, "files": {**clean["files"], f"data/{outside}": _sha256(member)}}
    manifest_path.write_text(json.dumps(hostile))
    with pytest.raises(ValueError, match="outside the backup"):
        restore(target, tmp_path / "bk")
    assert not outside.exists()

    # A member that is a symlink to a file elsewhere (its checksum matches what it points to).
    secret = tmp_path / "secret.txt"
    secret.write_text("not for the data directory")
    (tmp_path / "bk" / "data" / "link.txt").symlink_to(secret)
    hostile = {**clean, "files": {**clean["files"], "data/link.txt": _sha256(secret)}}
    manifest_path.write_text(json.dumps(hostile))
    with pytest.raises(ValueError, match="symlink"):
        restore(target, tmp_path / "bk")
    assert not (target.data_dir / "link.txt").exists()
    assert not Path(target.database_url.removeprefix("sqlite:///")).exists()  # nothing touched

    manifest_path.write_text(json.dumps(clean))
    restore(target, tmp_path / "bk")  # the same backup without them restores
    assert count_scenes(target) == 1


def test_the_cli_round_trip_and_refusal_to_overwrite(original, tmp_path) -> None:
    settings, _, _, _ = original
    aogplan = str(Path(sys.executable).parent / "aogplan")
    env = {"AOGPLAN_DATA_DIR": str(settings.data_dir), "PATH": "/usr/bin:/bin"}
    made = subprocess.run(
        [aogplan, "backup", str(tmp_path / "bk")], env=env, capture_output=True, text=True
    )
    assert made.returncode == 0, made.stderr
    assert "backup written" in made.stdout
    # Restoring over a database that holds data needs --force (and a stopped service).
    refused = subprocess.run(
        [aogplan, "restore", str(tmp_path / "bk")], env=env, capture_output=True, text=True
    )
    assert refused.returncode == 1 and "--force" in refused.stderr
    restore(settings, tmp_path / "bk", force=True)
    assert count_scenes(settings) == 1
