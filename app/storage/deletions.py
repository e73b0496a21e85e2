"""Deleting a scene or an annotation: only at the version the caller read, and never without a
trace. Each delete writes a `deletions` row holding who deleted what, when, and the rows the
delete removed (a scene's objects, annotations and generated samples with their reviews), so
that work lost by mistake can be read back and re-created."""

from __future__ import annotations

import json
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import Annotation, Deletion, GeneratedSample
from app.storage.annotations import annotation_public, get_annotation
from app.storage.errors import Conflict
from app.storage.samples import sample_public
from app.storage.scenes import get_scene, scene_public


def _json(value: Any) -> Any:
    # Datetimes as ISO text: the snapshot is stored as JSON.
    return json.loads(json.dumps(value, default=lambda v: v.isoformat()))


def delete_scene(session: Session, scene_id: int, *, expected_version: int, by: str) -> Deletion:
    """Delete a scene with its objects, annotations and samples; the audit row keeps them."""
    scene = get_scene(session, scene_id, for_update=True)
    if scene.version != expected_version:
        raise Conflict(
            f"scene {scene_id} is at version {scene.version}, not {expected_version}",
            {"scene": scene_public(scene)},
        )
    annotations = session.scalars(
        select(Annotation).where(Annotation.scene_id == scene_id).order_by(Annotation.id)
    )
    samples = session.scalars(
        select(GeneratedSample)
        .where(GeneratedSample.scene_id == scene_id)
        .order_by(GeneratedSample.id)
    )
    snapshot = {
        "scene": scene_public(scene),
        "annotations": [annotation_public(a) for a in annotations],
        "samples": [sample_public(s) for s in samples],
    }
    deletion = Deletion(
        kind="scene", row_id=scene_id, deleted_by=by[:200], snapshot=_json(snapshot)
    )
    session.add(deletion)
    session.delete(scene)
    session.flush()
    return deletion


def delete_annotation(
    session: Session, annotation_id: int, *, expected_version: int, by: str
) -> Deletion:
    annotation = get_annotation(session, annotation_id, for_update=True)
    if annotation.version != expected_version:
        raise Conflict(
            f"annotation {annotation_id} is at version {annotation.version}, "
            f"not {expected_version}",
            {"annotation": annotation_public(annotation)},
        )
    snapshot = {"annotation": annotation_public(annotation)}
    deletion = Deletion(
        kind="annotation", row_id=annotation_id, deleted_by=by[:200], snapshot=_json(snapshot)
    )
    session.add(deletion)
    session.delete(annotation)
    session.flush()
    return deletion


def list_deletions(session: Session, *, limit: int, offset: int) -> tuple[list[Deletion], int]:
    """Newest first."""
    rows = session.scalars(
        select(Deletion).order_by(Deletion.id.desc()).limit(limit).offset(offset)
    )
    total = session.scalar(select(func.count()).select_from(Deletion)) or 0
    return list(rows), total


def deletion_public(row: Deletion) -> dict[str, Any]:
    return {
        "id": row.id,
        "kind": row.kind,
        "row_id": row.row_id,
        "deleted_by": row.deleted_by,
        "deleted_at": row.deleted_at,
        "snapshot": row.snapshot,
    }
