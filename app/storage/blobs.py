"""The shared artifact store: checkpoints and scene images as content-addressed blobs.

Every process that shares the database (servers and workers on any machine) reads the same
bytes from the `blobs` table (BLOB on SQLite, bytea on PostgreSQL), keyed by their sha256.
The data directory of each process is only a cache of them: `cached_file()` returns a local
file after checking it against its sha256, and fetches the bytes again when the file is
missing or damaged.

Consistency, without a second storage system to keep in step:
- a row that refers to a blob (a model version, a scene's image) is written in the same
  transaction as `put()` of its bytes, so it never exists without them;
- `put()` of bytes already stored only renews their `touched_at`;
- `collect_garbage()` deletes blobs that no row refers to and that nobody touched for the grace
  period. The delete re-checks `touched_at`, so a writer that refers to the bytes again at the
  same moment keeps them (PostgreSQL re-evaluates the condition on the locked row; SQLite
  runs the whole collection under its write lock).

Rows that refer to blobs: `model_versions.checksum`, `scenes.image` (`images/<sha256>.<ext>`)
and the scene a `deletions` row keeps (so that a scene deleted by mistake can be re-created
with its image). A new table that refers to blobs must be added to `referenced()`.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import logging
import os
import secrets
import threading
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import delete, select, update
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.orm import Session

from app.db import Database
from app.models import BLOB_KINDS, Blob, Deletion, ModelVersion, Scene, utcnow

log = logging.getLogger(__name__)

HEX = frozenset("0123456789abcdef")


class MissingBlob(LookupError):
    """The store has no bytes under this sha256 (nor does the local cache)."""


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def is_sha256(value: str) -> bool:
    return len(value) == 64 and set(value) <= HEX


def image_key(relative: str | None) -> str | None:
    """The blob key of a scene's stored image (`images/<sha256>.<ext>`), or None."""
    if not relative:
        return None
    stem = Path(relative).stem
    return stem if is_sha256(stem) else None


# Writing -----------------------------------------------------------------------------------


def put(session: Session, data: bytes, *, kind: str) -> str:
    """Store `data` (once per content) in this transaction; returns its sha256."""
    if kind not in BLOB_KINDS:
        raise ValueError(f"blob kind {kind!r}; allowed: {', '.join(BLOB_KINDS)}")
    sha = sha256_bytes(data)
    now = utcnow()
    dialect = session.get_bind().dialect.name
    insert = pg_insert if dialect == "postgresql" else sqlite_insert
    statement = insert(Blob).values(
        sha256=sha, kind=kind, size_bytes=len(data), data=data, created_at=now, touched_at=now
    )
    # One statement, race-free: two writers storing the same bytes both succeed.
    session.execute(
        statement.on_conflict_do_update(index_elements=["sha256"], set_={"touched_at": now})
    )
    return sha


def put_file(session: Session, path: Path, *, kind: str, expected_sha256: str | None = None) -> str:
    """`put()` the bytes of a local file; with `expected_sha256`, refuse other bytes."""
    data = path.read_bytes()
    sha = sha256_bytes(data)
    if expected_sha256 is not None and sha != expected_sha256:
        raise ValueError(f"{path}: its sha256 {sha} is not the expected {expected_sha256}")
    return put(session, data, kind=kind)


def touch(session: Session, sha: str) -> bool:
    """Renew a stored blob's `touched_at` (a new reference to bytes already stored)."""
    result = session.execute(update(Blob).where(Blob.sha256 == sha).values(touched_at=utcnow()))
    return result.rowcount == 1


# Reading -----------------------------------------------------------------------------------


def exists(session: Session, sha: str) -> bool:
    return session.scalar(select(Blob.sha256).where(Blob.sha256 == sha)) is not None


def read(session: Session, sha: str) -> bytes:
    """The bytes stored under `sha`, checked against it; MissingBlob if there are none."""
    data = session.scalar(select(Blob.data).where(Blob.sha256 == sha))
    if data is None:
        raise MissingBlob(f"no blob {sha} in the shared store")
    data = bytes(data)  # psycopg returns a memoryview for bytea
    if sha256_bytes(data) != sha:
        raise ValueError(f"blob {sha} in the shared store does not match its sha256 (corrupt)")
    return data


# The local cache ---------------------------------------------------------------------------

# Files this process has checked, by (path, size, mtime): a page of thumbnails must not hash
# every image on every request.
_verified: dict[Path, tuple[int, int]] = {}
_verified_lock = threading.Lock()


def _stat_key(path: Path) -> tuple[int, int] | None:
    try:
        stat = path.stat()
    except FileNotFoundError:
        return None
    return stat.st_size, stat.st_mtime_ns


def _write_atomic(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.with_name(f".cache-{secrets.token_hex(8)}.tmp")
    with temp.open("wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    temp.replace(path)


def cached_file(session: Session, sha: str, path: Path) -> Path:
    """`path`, holding the bytes of blob `sha`: the cached file if it matches, else fetched.

    MissingBlob if neither the cache nor the store has them.
    """
    key = _stat_key(path)
    if key is not None:
        with _verified_lock:
            if _verified.get(path) == key:
                return path
        if sha256_file(path) == sha:
            with _verified_lock:
                _verified[path] = key
            return path
        log.warning("cached %s does not match its sha256 %s: fetching it again", path, sha)
    _write_atomic(path, read(session, sha))
    stat = _stat_key(path)
    if stat is not None:
        with _verified_lock:
            _verified[path] = stat
    return path


def cached_file_from(database: Database, sha: str, path: Path) -> Path:
    """`cached_file()` in a read-only transaction of its own (no session at hand)."""
    if _stat_key(path) is not None and sha256_file(path) == sha:
        return path
    with database.transaction(readonly=True) as session:
        return cached_file(session, sha, path)


# Garbage collection ------------------------------------------------------------------------


def referenced(session: Session) -> set[str]:
    """Every sha256 that a row refers to."""
    keys = set(session.scalars(select(ModelVersion.checksum)))
    images = list(session.scalars(select(Scene.image).where(Scene.image.is_not(None))))
    for snapshot in session.scalars(select(Deletion.snapshot).where(Deletion.kind == "scene")):
        scene = snapshot.get("scene") if isinstance(snapshot, dict) else None
        if isinstance(scene, dict) and isinstance(scene.get("image"), str):
            images.append(scene["image"])
    for relative in images:
        key = image_key(relative)
        if key is not None:
            keys.add(key)
    return keys


@dataclass(frozen=True)
class Collected:
    deleted: int
    bytes_freed: int


def collect_garbage(database: Database, *, grace_seconds: float) -> Collected:
    """Delete blobs no row refers to, untouched for `grace_seconds` (see the module docstring)."""
    cutoff = utcnow() - dt.timedelta(seconds=grace_seconds)
    deleted = freed = 0
    with database.transaction() as session:
        old = session.execute(
            select(Blob.sha256, Blob.size_bytes).where(Blob.touched_at < cutoff)
        ).all()
        if not old:
            return Collected(0, 0)
        keep = referenced(session)
        victims = [(sha, size) for sha, size in old if sha not in keep]
        for start in range(0, len(victims), 500):
            batch = victims[start : start + 500]
            result = session.execute(
                delete(Blob).where(
                    Blob.sha256.in_([sha for sha, _ in batch]), Blob.touched_at < cutoff
                )
            )
            deleted += result.rowcount
            freed += sum(size for _, size in batch)
    if deleted:
        log.info("removed %d unreferenced blobs (%d bytes)", deleted, freed)
    return Collected(deleted, freed)
