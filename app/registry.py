"""The model registry: every trained model is a numbered version of its kind; one is active.

A checkpoint's bytes live in the shared store (app/storage/blobs.py: the database every
server and worker shares); `<data_dir>/models/<kind>/` is only this machine's cache of them.
Writing a version:
1. the checkpoint is written by `ml.checkpoint.save_checkpoint` (temp name, fsync, rename)
   into the local cache, and its sha256 is returned;
2. one transaction checks the job's lease (a worker whose lease ended registers nothing),
   stores the bytes, inserts the version row and, if asked, makes it the active one. A version
   row therefore never exists without its bytes, and a lost lease changes nothing.
A crash after 1 and before 2 leaves an unreferenced cache file and no row; `clean_stray_files()`
(run when the service or a worker starts) removes such files and temp files.

What a serving process holds, the loaded active model of each kind, is app.model_cache.
"""

from __future__ import annotations

import hashlib
import logging
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import func, select, text, update
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import Database, get_database
from app.jobs.queue import check_lease
from app.models import MODEL_KINDS, ModelVersion, utcnow
from app.storage import blobs
from app.storage.errors import Conflict, InvalidInput, NotFound
from ml.models import describe, model_kind

if TYPE_CHECKING:
    from app.jobs.queue import Claim

log = logging.getLogger(__name__)

CHECKPOINT_SUFFIX = ".pt"


def check_kind(kind: str) -> str:
    if kind not in MODEL_KINDS:
        raise InvalidInput(
            "kind",
            f"unknown model kind {kind!r}; allowed: {', '.join(MODEL_KINDS)}",
            list(MODEL_KINDS),
        )
    return kind


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def version_public(version: ModelVersion) -> dict[str, Any]:
    return {
        "id": version.id,
        "kind": version.kind,
        "version": version.version,
        "active": version.active,
        "checkpoint": version.checkpoint,
        "checksum": version.checksum,
        "size_bytes": version.size_bytes,
        "domain_hash": version.domain_hash,
        "config": version.config,
        "data_ids": {k: len(v) if isinstance(v, list) else v for k, v in version.data_ids.items()},
        "metrics": version.metrics,
        "job_id": version.job_id,
        "created_at": version.created_at.isoformat() if version.created_at else None,
        "activated_at": version.activated_at.isoformat() if version.activated_at else None,
    }


# Writing ---------------------------------------------------------------------------------


def write_checkpoint(
    settings: Settings, kind: str, model: Any, *, domain: Any, step: int, metrics: dict
) -> tuple[str, str, int]:
    """Step 1: the checkpoint file. Returns (path relative to data_dir, sha256, size)."""
    from ml.checkpoint import save_checkpoint  # deferred: torch, only to save a model

    folder = settings.models_dir / check_kind(kind)
    folder.mkdir(parents=True, exist_ok=True)
    # A unique name, never reused: a version's file is never overwritten under a reader.
    path = (
        folder
        / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}{CHECKPOINT_SUFFIX}"
    )
    checksum = save_checkpoint(path, model, domain=domain, step=step, metrics=metrics)
    return str(path.relative_to(settings.data_dir)), checksum, path.stat().st_size


def record_version(
    session: Session,
    *,
    kind: str,
    checkpoint: str,
    checksum: str,
    size_bytes: int,
    domain_hash: str,
    config: dict,
    data_ids: dict,
    metrics: dict,
    history: list | None = None,
    job_id: int | None = None,
    activate: bool = False,
) -> ModelVersion:
    """Step 2: the version row, numbered after the kind's newest one."""
    check_kind(kind)
    if session.get_bind().dialect.name == "postgresql":
        # Two jobs finishing at once must not both take version N.
        session.execute(
            text("SELECT pg_advisory_xact_lock(:k)"), {"k": 7234100 + MODEL_KINDS.index(kind)}
        )
    number = (
        session.scalar(select(func.max(ModelVersion.version)).where(ModelVersion.kind == kind)) or 0
    ) + 1
    version = ModelVersion(
        kind=kind,
        version=number,
        checkpoint=checkpoint,
        checksum=checksum,
        size_bytes=size_bytes,
        domain_hash=domain_hash,
        config=config,
        data_ids=data_ids,
        metrics=metrics,
        history=history or [],
        job_id=job_id,
        active=False,
    )
    session.add(version)
    session.flush()
    if activate:
        _make_active(session, version)
    return version


def save_model(
    database: Database,
    settings: Settings,
    *,
    kind: str,
    model: Any,
    domain: Any,
    config: dict,
    data_ids: dict,
    metrics: dict,
    history: list | None = None,
    job_id: int | None = None,
    activate: bool = False,
    step: int = 0,
    lease: Claim | None = None,
    before_record: Callable[[Path], None] | None = None,
) -> ModelVersion:
    """Write the checkpoint, then store and record the version (see the module docstring).

    The stored config (the model config's `architecture` and `training` parts, and what the
    job adds: its seed, ...) also names the model's kind and what that is (`model`, `summary`:
    ml.models.describe), so that a version says which architecture it is where people look.

    `lease`: the job's claim; the version is recorded only while it still holds (LeaseLost
    otherwise, and nothing is recorded). `before_record` runs between the two steps (tests use
    it to crash, or to lose the lease, right there).
    """
    model_name = model_kind(model)
    config = {
        **config,
        "model": model_name,
        "summary": describe(model_name, getattr(model, "config", None)),
    }
    relative, checksum, size = write_checkpoint(
        settings, kind, model, domain=domain, step=step, metrics=metrics.get("val", metrics)
    )
    if before_record is not None:
        before_record(settings.data_dir / relative)
    try:
        with database.transaction() as session:
            if lease is not None:
                # In this transaction, before any write: on PostgreSQL the job row stays
                # locked until the commit, so the lease cannot be taken over in between.
                check_lease(session, lease)
            blobs.put_file(
                session, settings.data_dir / relative, kind="checkpoint", expected_sha256=checksum
            )
            version = record_version(
                session,
                kind=kind,
                checkpoint=relative,
                checksum=checksum,
                size_bytes=size,
                domain_hash=domain.hash(),
                config=config,
                data_ids=data_ids,
                metrics=metrics,
                history=history,
                job_id=job_id,
                activate=activate,
            )
            return version
    except BaseException:
        (settings.data_dir / relative).unlink(missing_ok=True)
        raise


def set_metrics(session: Session, version_id: int, split: str, metrics: dict) -> ModelVersion:
    """Record a version's metrics on one split (what the evaluate job stores)."""
    version = session.get(ModelVersion, version_id)
    if version is None:
        raise NotFound("model version", version_id)
    version.metrics = {**version.metrics, split: metrics}
    session.flush()
    return version


# Reading, activating ---------------------------------------------------------------------


def list_versions(session: Session, kind: str | None = None) -> list[ModelVersion]:
    query = select(ModelVersion)
    if kind is not None:
        query = query.where(ModelVersion.kind == check_kind(kind))
    return list(session.scalars(query.order_by(ModelVersion.kind, ModelVersion.version.desc())))


def get_version(session: Session, kind: str, version: int) -> ModelVersion:
    row = session.scalars(
        select(ModelVersion).where(
            ModelVersion.kind == check_kind(kind), ModelVersion.version == version
        )
    ).first()
    if row is None:
        raise NotFound(f"{kind} version", version)
    return row


def active_version(session: Session, kind: str) -> ModelVersion | None:
    return session.scalars(
        select(ModelVersion).where(ModelVersion.kind == check_kind(kind), ModelVersion.active)
    ).first()


def _make_active(session: Session, version: ModelVersion) -> None:
    # Deactivate first and flush: the partial unique index allows one active row per kind.
    session.execute(
        update(ModelVersion)
        .where(
            ModelVersion.kind == version.kind, ModelVersion.active, ModelVersion.id != version.id
        )
        .values(active=False)
    )
    session.flush()
    version.active = True
    version.activated_at = utcnow()
    session.flush()


def ensure_stored(session: Session, settings: Settings, row: ModelVersion) -> None:
    """Conflict unless the version's checkpoint is whole in the shared store.

    A version from before the store (its file only in this data directory) is stored now,
    once its file matches the checksum: what `aogplan db migrate-artifacts` does for all.
    """
    label = f"{row.kind} version {row.version}"
    if blobs.exists(session, row.checksum):
        try:
            blobs.read(session, row.checksum)
        except ValueError:
            raise Conflict(
                f"{label}: its checkpoint in the shared store does not match the stored checksum "
                "(corrupt); refusing to activate it",
                version_public(row),
            ) from None
        blobs.touch(session, row.checksum)
        return
    path = settings.data_dir / row.checkpoint
    if not path.is_file():
        raise Conflict(
            f"{label}: its checkpoint {row.checkpoint} is missing (neither in the shared store "
            "nor in this data directory)",
            version_public(row),
        )
    if sha256_of(path) != row.checksum:
        raise Conflict(
            f"{label}: its checkpoint {row.checkpoint} does not match the stored checksum "
            "(corrupt or replaced); refusing to activate it",
            version_public(row),
        )
    blobs.put_file(session, path, kind="checkpoint", expected_sha256=row.checksum)


def activate(session: Session, settings: Settings, kind: str, version: int) -> ModelVersion:
    """Make `version` the active one of its kind, after checking its checkpoint is whole."""
    row = get_version(session, kind, version)
    ensure_stored(session, settings, row)
    if not row.active:
        _make_active(session, row)
    return row


def roll_back(session: Session, settings: Settings, kind: str) -> ModelVersion:
    """Re-activate the version that was active before the current one."""
    current = active_version(session, kind)
    query = select(ModelVersion).where(
        ModelVersion.kind == kind, ModelVersion.activated_at.is_not(None), ~ModelVersion.active
    )
    previous = session.scalars(query.order_by(ModelVersion.activated_at.desc()).limit(1)).first()
    if previous is None:
        now = f"version {current.version}" if current else "none"
        raise Conflict(f"no earlier active {kind} version to roll back to (active: {now})")
    return activate(session, settings, kind, previous.version)


# Start-up hygiene ------------------------------------------------------------------------


def clean_stray_files(
    database: Database, settings: Settings, *, min_age_s: float = 60.0
) -> list[Path]:
    """Delete files under models/ that no version references: temp files of an interrupted
    write and checkpoints whose version was never recorded (a crash between the two steps).

    Files younger than `min_age_s` are left alone: another worker may be between its steps.
    """
    root = settings.models_dir
    if not root.is_dir():
        return []
    with database.transaction(readonly=True) as session:
        referenced = {
            settings.data_dir / p for p in session.scalars(select(ModelVersion.checkpoint))
        }
    now = time.time()
    removed = []
    for path in root.rglob("*"):
        if not path.is_file() or path in referenced:
            continue
        if now - path.stat().st_mtime < min_age_s:
            continue
        path.unlink(missing_ok=True)
        removed.append(path)
    for path in removed:
        log.warning("removed stray model file %s (no registry version refers to it)", path)
    return removed


def load_version_file(settings: Settings, row: ModelVersion, domain: Any) -> Any:
    """Load a version's checkpoint: from the local cache when it matches the checksum, else
    fetched from the shared store into the cache first."""
    from ml.checkpoint import load_checkpoint  # deferred: torch, only to load a model

    path = settings.data_dir / row.checkpoint
    try:
        blobs.cached_file_from(get_database(settings), row.checksum, path)
    except blobs.MissingBlob:
        raise ValueError(
            f"{row.kind} v{row.version}: its checkpoint is neither in the shared store nor in "
            "this data directory (run `aogplan db migrate-artifacts` where the file is)"
        ) from None
    return load_checkpoint(path, domain)
