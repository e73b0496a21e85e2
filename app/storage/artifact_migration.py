"""`aogplan db migrate-artifacts`: move an installation's local checkpoints and scene images
into the shared store (app/storage/blobs.py), so that every server and worker sharing the
database can read them.

Run it on the machine whose data directory holds the files (before the store existed they
were only there). It is idempotent: bytes already stored are counted, not written again; a
file that does not match its recorded sha256 is reported and left out, never stored under the
wrong key. Each chunk of files is one transaction, so the write lock is never held long.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import select

from app.config import Settings
from app.db import Database
from app.models import ModelVersion, Scene
from app.storage import blobs

CHUNK = 200


@dataclass
class ArtifactCount:
    moved: int = 0
    moved_bytes: int = 0
    already_stored: int = 0
    # What this data directory cannot supply: "<what>: <why>"
    problems: list[str] = field(default_factory=list)


@dataclass
class MigrationReport:
    checkpoints: ArtifactCount = field(default_factory=ArtifactCount)
    images: ArtifactCount = field(default_factory=ArtifactCount)

    def lines(self) -> list[str]:
        out = []
        for name, count in (("checkpoints", self.checkpoints), ("images", self.images)):
            out.append(
                f"{name}: moved {count.moved} ({count.moved_bytes} bytes), already in the store "
                f"{count.already_stored}, not movable from here {len(count.problems)}"
            )
            out.extend(f"  {problem}" for problem in count.problems[:20])
            if len(count.problems) > 20:
                out.append(f"  ... and {len(count.problems) - 20} more")
        return out


def _move(
    database: Database,
    data_dir: Path,
    items: list[tuple[str, str, str]],
    kind: str,
    count: ArtifactCount,
) -> None:
    """items: (label, sha256, path relative to data_dir)."""
    for start in range(0, len(items), CHUNK):
        with database.transaction() as session:
            for label, sha, relative in items[start : start + CHUNK]:
                if blobs.exists(session, sha):
                    count.already_stored += 1
                    continue
                path = data_dir / relative
                if not path.is_file():
                    count.problems.append(f"{label}: {relative} is not in this data directory")
                    continue
                data = path.read_bytes()
                if blobs.sha256_bytes(data) != sha:
                    count.problems.append(f"{label}: {relative} does not match its sha256 {sha}")
                    continue
                blobs.put(session, data, kind=kind)
                count.moved += 1
                count.moved_bytes += len(data)


def migrate_artifacts(database: Database, settings: Settings) -> MigrationReport:
    report = MigrationReport()
    with database.transaction(readonly=True) as session:
        versions = [
            (f"{kind} v{number}", checksum, checkpoint)
            for kind, number, checksum, checkpoint in session.execute(
                select(
                    ModelVersion.kind,
                    ModelVersion.version,
                    ModelVersion.checksum,
                    ModelVersion.checkpoint,
                ).order_by(ModelVersion.id)
            )
        ]
        images: dict[str, tuple[str, str, str]] = {}
        for scene_id, relative in session.execute(
            select(Scene.id, Scene.image).where(Scene.image.is_not(None)).order_by(Scene.id)
        ):
            key = blobs.image_key(relative)
            if key is None:
                report.images.problems.append(
                    f"scene {scene_id}: {relative} is not named by its sha256"
                )
            elif key not in images:  # scenes may share one image
                images[key] = (f"scene {scene_id}", key, relative)
    _move(database, settings.data_dir, versions, "checkpoint", report.checkpoints)
    _move(database, settings.data_dir, list(images.values()), "image", report.images)
    return report
