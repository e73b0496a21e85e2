"""Export of scenes + annotations as JSONL, the rows app.storage.transfer imports: one per
annotation and one per scene without any (plus `name`, `annotator`, `comment` and the
versions read, `scene_version` and `annotation_version`); a scene collected for no particular
task exports `task: null`.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.config import Settings
from app.models import Annotation, Scene
from app.storage import blobs
from app.storage.scenes import scene_payload


def export_rows(session: Session, *, splits: list[str] | None = None) -> Iterator[dict[str, Any]]:
    """Every scene as rows of the import format, one per annotation (or one if none)."""
    query = select(Scene).order_by(Scene.id)
    if splits:
        query = query.where(Scene.split.in_(splits))
    # All annotations in one query (thousands of small rows), not one query per scene.
    by_scene: dict[int, list[Annotation]] = {}
    annotation_query = select(Annotation).join(Scene, Scene.id == Annotation.scene_id)
    if splits:
        annotation_query = annotation_query.where(Scene.split.in_(splits))
    for annotation in session.scalars(annotation_query.order_by(Annotation.id)):
        by_scene.setdefault(annotation.scene_id, []).append(annotation)
    for scene in session.scalars(query):
        annotations = by_scene.get(scene.id, [])
        base = {
            "id": scene.external_id or f"scene-{scene.id}",
            "split": scene.split,
            "scene": scene_payload(scene),
            "image": scene.image,
            "image_size": [scene.width, scene.height] if scene.width else None,
            "source": scene.source,
            "name": scene.name,
            "scene_version": scene.version,
        }
        if not annotations:
            yield {
                **base,
                "task": scene.task.name if scene.task else None,
                "choices": None,
                "plan": None,
                "feasible": None,
            }
        for annotation in annotations:
            yield {
                **base,
                "task": annotation.task.name,
                "choices": list(annotation.choices),
                "plan": list(annotation.plan),
                "feasible": annotation.feasible,
                "annotator": annotation.annotator,
                "comment": annotation.comment,
                "annotation_version": annotation.version,
            }


def export_jsonl(
    session: Session,
    out: IO[str],
    *,
    splits: list[str] | None = None,
    settings: Settings | None = None,
    images_to: Path | None = None,
) -> int:
    """Write the rows to `out`; with `images_to`, copy the images there (paths relative to it)."""
    count = 0
    for row in export_rows(session, splits=splits):
        if images_to is not None and settings is not None and row["image"]:
            source = settings.data_dir / row["image"]
            target = images_to / "images" / source.name
            target.parent.mkdir(parents=True, exist_ok=True)
            key = blobs.image_key(row["image"])
            if key is not None and not target.exists():
                with contextlib.suppress(blobs.MissingBlob):
                    blobs.cached_file(session, key, source)
            if source.is_file() and not target.exists():
                target.write_bytes(source.read_bytes())
            row["image"] = f"images/{source.name}"
        out.write(json.dumps(row, separators=(", ", ": ")) + "\n")
        count += 1
    return count
