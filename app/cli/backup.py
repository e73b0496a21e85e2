"""`aogplan backup OUT` and `aogplan restore IN [--force]`: the database and the data directory.

`backup` writes a directory OUT with
- `aogplan.db`: a consistent copy of the SQLite database made with SQLite's online backup API
  (safe while the service and workers write: it copies one committed state, WAL included);
- `data/`: the data directory's files (benchmark files; images and checkpoints only where their
  bytes are not in the database: the local cache of the shared store is left out, the copy of
  the database holds those bytes), copied after the database;
- `manifest.json`: when, from which schema revision, and the sha256 of every file.
Stop the service before `restore`: it verifies every checksum first, then replaces the database
(online backup API again) and copies the files back. Backups hold password hashes and the
session secret: keep them where the database itself may be kept.
PostgreSQL deployments back up with `pg_dump` (this command says so).
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import shutil
import sqlite3
from pathlib import Path, PurePosixPath
from typing import Any

from sqlalchemy.engine import make_url

from app.config import get_settings
from app.db import current_revision, get_database

MANIFEST = "manifest.json"
DB_NAME = "aogplan.db"
FORMAT = 1


def register(subparsers: Any) -> None:
    backup = subparsers.add_parser(
        "backup",
        help="write a consistent copy of the database and the data directory",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    backup.add_argument("out", type=Path, help="a directory to create (must not exist or be empty)")
    backup.set_defaults(func=run_backup)
    restore = subparsers.add_parser(
        "restore",
        help="bring back a backup made by `aogplan backup` (stop the service first)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    restore.add_argument("source", type=Path, help="the directory `aogplan backup` wrote")
    restore.add_argument(
        "--force", action="store_true", help="replace a database that already holds data"
    )
    restore.set_defaults(func=run_restore)


def _sqlite_path(settings: Any) -> Path:

    if not settings.is_sqlite:
        raise ValueError(
            "backup and restore copy SQLite databases; for PostgreSQL use pg_dump / pg_restore "
            "(and copy the data directory)"
        )
    database = make_url(settings.database_url).database
    if not database or database == ":memory:":
        raise ValueError(f"database_url {settings.database_url!r} names no database file")
    return Path(database).resolve()


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _data_files(data_dir: Path, skip: set[Path]) -> list[Path]:
    """Files of the data directory to copy: not the live database, its WAL, or temp files."""
    if not data_dir.is_dir():
        return []
    files = []
    for path in sorted(data_dir.rglob("*")):
        if not path.is_file() or path.is_symlink() or path.resolve() in skip:
            continue
        if path.name.startswith(".") and path.name != ".keep" or path.suffix == ".tmp":
            continue
        files.append(path)
    return files


def _stored_blobs(db_path: Path) -> set[str]:
    """The sha256 of every blob in a database copy (none before the artifact store)."""
    connection = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=30)
    try:
        return {row[0] for row in connection.execute("SELECT sha256 FROM blobs")}
    except sqlite3.OperationalError:
        return set()
    finally:
        connection.close()


def _copy_database(source: Path, target: Path) -> None:
    """SQLite's online backup: one consistent committed state, even under concurrent writes."""
    target.parent.mkdir(parents=True, exist_ok=True)
    src = sqlite3.connect(f"file:{source}?mode=ro", uri=True, timeout=30)
    dst = sqlite3.connect(target, timeout=30)
    try:
        with dst:
            src.backup(dst)
    finally:
        dst.close()
        src.close()


def backup(settings: Any, out: Path) -> dict[str, Any]:
    """Write the backup directory; returns its manifest."""

    db_path = _sqlite_path(settings)
    if not db_path.exists():
        raise FileNotFoundError(f"no database at {db_path}; nothing to back up")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ValueError(f"{out} exists and is not an empty directory; choose a new one")
    revision = current_revision(get_database(settings))
    out.mkdir(parents=True, exist_ok=True)
    _copy_database(db_path, out / DB_NAME)
    skip = {db_path, Path(f"{db_path}-wal"), Path(f"{db_path}-shm"), Path(f"{db_path}-journal")}
    files: dict[str, str] = {DB_NAME: _sha256(out / DB_NAME)}
    data_dir = settings.data_dir
    stored = _stored_blobs(out / DB_NAME)
    caches = {settings.images_dir.resolve(), settings.models_dir.resolve()}
    cached = 0
    for path in _data_files(data_dir, skip):
        relative = path.relative_to(data_dir).as_posix()
        if caches & set(path.resolve().parents) and _sha256(path) in stored:
            cached += 1  # the database copy holds these bytes
            continue
        target = out / "data" / relative
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
        files[f"data/{relative}"] = _sha256(target)
    manifest = {
        "format": FORMAT,
        "created_at": dt.datetime.now(dt.UTC).isoformat(),
        "revision": revision,
        "files": files,
        "cache_files_left_out": cached,
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def _verify(source: Path) -> dict[str, Any]:
    manifest_path = source / MANIFEST
    if not manifest_path.is_file():
        raise FileNotFoundError(f"{source} has no {MANIFEST}: not a backup made by aogplan backup")
    try:
        manifest = json.loads(manifest_path.read_text())
        files = manifest["files"]
    except (ValueError, KeyError, TypeError):
        raise ValueError(f"{manifest_path} is not a valid backup manifest") from None
    if manifest.get("format") != FORMAT:
        raise ValueError(f"backup format {manifest.get('format')!r}; this version reads {FORMAT}")
    for relative in files:
        _member(source, relative)
    for relative, checksum in files.items():
        path = source / relative
        if not path.is_file():
            raise FileNotFoundError(f"backup is incomplete: {relative} is missing")
        if _sha256(path) != checksum:
            raise ValueError(f"backup is damaged: {relative} does not match its checksum")
    return manifest


def _member(source: Path, relative: Any) -> Path:
    """The backup's file `relative` names, refused unless it is a plain file inside the backup.

    A manifest is data from wherever the backup came from: a key such as `data//home/u/x` or
    `data/../../x`, or a member that is a symlink, could make restore read or write outside
    the backup and the data directory. Only normalized relative paths under `data/` (and the
    database) are taken, and none whose resolution goes through a symlink.
    """
    refused = ValueError(f"backup manifest names a file outside the backup: {relative!r}")
    if not isinstance(relative, str) or "\\" in relative or "\x00" in relative:
        raise refused
    pure = PurePosixPath(relative)
    if pure.is_absolute() or str(pure) != relative or ".." in pure.parts:
        raise refused
    if relative != DB_NAME and (len(pure.parts) < 2 or pure.parts[0] != "data"):
        raise refused
    root = source.resolve()
    path = root.joinpath(*pure.parts)
    if path.resolve() != path:  # a symlink on the way
        raise ValueError(f"backup member {relative!r} is a symlink; restore takes plain files")
    return path


def _target(data_dir: Path, relative: str) -> Path:
    """Where restore writes member `relative`: inside the data directory, or ValueError."""
    root = data_dir.resolve()
    target = root.joinpath(*PurePosixPath(relative).parts[1:])
    if not target.resolve().is_relative_to(root):
        raise ValueError(f"backup member {relative!r} would be written outside {data_dir}")
    return target


def _has_data(db_path: Path) -> bool:
    if not db_path.exists() or db_path.stat().st_size == 0:
        return False
    connection = sqlite3.connect(db_path, timeout=30)
    try:
        tables = [r[0] for r in connection.execute("SELECT name FROM sqlite_master")]
        return any(t != "alembic_version" for t in tables)
    finally:
        connection.close()


def restore(settings: Any, source: Path, *, force: bool = False) -> dict[str, Any]:
    """Verify the backup, then replace the database and copy its files back."""
    manifest = _verify(source)
    # Every target is checked before anything is replaced.
    targets = {r: _target(settings.data_dir, r) for r in manifest["files"] if r != DB_NAME}
    db_path = _sqlite_path(settings)
    if _has_data(db_path) and not force:
        raise ValueError(
            f"{db_path} already holds data; stop the service and pass --force to replace it"
        )
    db_path.parent.mkdir(parents=True, exist_ok=True)
    # Backup API in the other direction: the live file (and its WAL) is rewritten in place.
    _copy_database(source / DB_NAME, db_path)
    for relative, target in targets.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(_member(source, relative), target, follow_symlinks=False)
    return manifest


def run_backup(args: argparse.Namespace) -> int:

    manifest = backup(get_settings(), args.out)
    n = len(manifest["files"]) - 1
    revision = manifest["revision"]
    cached = manifest["cache_files_left_out"]
    print(
        f"backup written to {args.out}: the database (revision {revision}, with the stored "
        f"checkpoints and images) and {n} files ({cached} cached copies left out)"
    )
    return 0


def run_restore(args: argparse.Namespace) -> int:

    manifest = restore(get_settings(), args.source, force=args.force)
    n = len(manifest["files"]) - 1
    print(
        f"restored {args.source} (made {manifest['created_at']}, revision "
        f"{manifest['revision']}): the database and {n} files; the service migrates on start"
    )
    return 0
