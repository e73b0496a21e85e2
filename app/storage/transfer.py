"""Import and export of scenes + annotations as JSONL, the format `aogplan data build` writes:

    {"id": "train-00001", "split": "train", "task": "make_tea",
     "scene": {"objects": [...], "agent": {"x": 0.5, "y": 1.0}},
     "image": "images/train-00001.png", "image_size": [640, 480],
     "choices": [0, 1, 0], "plan": ["move_to(cup)", ...], "feasible": true,
     "source": "synthetic"}

`id` names the scene: importing a row whose id is known updates that scene (or leaves it
alone when nothing changed), so an import can be re-run. Rows with `choices` (or only a
`plan`) carry an annotation of (scene, task); pool rows have `choices: null`. `image` is a
path relative to the JSONL file's folder (for an upload: the folder its images are staged in);
it may not leave that folder.
Export (app.storage.export) writes the same rows.

Every bad row is skipped and reported with its line number and the reason; the good rows are
imported, in chunks of one transaction each so an import never holds the write lock long.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import Database
from app.errors import validation_fields, where
from app.models import SPLITS, Scene
from app.schemas import ImportRow
from app.storage import blobs
from app.storage.annotations import find_annotation, plan_of, save_annotation
from app.storage.domain import aog_for_version, current_domain, current_version, get_task
from app.storage.errors import InvalidInput
from app.storage.import_images import resolve_inside, store_image_file
from app.storage.scenes import create_scene, scene_payload, update_scene, validate_scene
from ml.domain.domain import Domain
from ml.domain.errors import ChoiceError, PlanError, SceneError

CHUNK_ROWS = 200
StoredImage = tuple[str, int, int]  # (path under data_dir, width, height)
ANNOTATION_SOURCE = {"synthetic": "oracle"}  # a benchmark row's label comes from the oracle


@dataclass(frozen=True)
class Rejected:
    row: int | str  # the line number (JSONL) or the element (COCO: "images[3]")
    reason: str


@dataclass
class ImportReport:
    created: int = 0
    updated: int = 0
    unchanged: int = 0
    annotations: int = 0
    rejected: list[Rejected] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "created": self.created,
            "updated": self.updated,
            "unchanged": self.unchanged,
            "annotations": self.annotations,
            "rejected": [{"row": r.row, "reason": r.reason} for r in self.rejected],
        }

    def summary(self) -> str:
        text = (
            f"{self.created} scenes created, {self.updated} updated, {self.unchanged} unchanged, "
            f"{self.annotations} annotations saved, {len(self.rejected)} rows rejected"
        )
        shown = [f"  row {r.row}: {r.reason}" for r in self.rejected[:50]]
        if len(self.rejected) > 50:
            shown.append(f"  ... and {len(self.rejected) - 50} more")
        return "\n".join([text, *shown])


# JSONL import ----------------------------------------------------------------------------


@dataclass
class SceneRow:
    line: int
    external_id: str | None
    split: str
    task: str | None
    scene: dict[str, Any]
    choices: list[int] | None
    plan: list[str] | None
    source: str
    name: str
    annotator: str
    comment: str
    image: StoredImage | None
    scene_version: int | None = None
    annotation_version: int | None = None
    # The local file of `image`: its bytes go into the shared store with the row.
    image_file: Path | None = None


def read_row(
    text: str, settings: Settings, roots: list[Path], trusted: bool
) -> tuple[ImportRow, tuple[str, int, int] | None]:
    """A row checked against the API's bounds, with its image stored; no database needed.

    This runs outside the import's write transaction: decoding and re-encoding an image (up to
    40 megapixels) or reading a long row must not hold the lock that logins, autosaves and
    worker heartbeats wait for.
    """
    try:
        row = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInput("", f"not valid JSON ({exc.msg} at column {exc.colno})") from None
    if not isinstance(row, dict):
        raise InvalidInput("", "a row is a JSON object")
    if "scene" not in row:
        raise InvalidInput("scene", "missing; every row needs its scene")
    split = row.get("split") or "pool"
    if split not in SPLITS:
        raise InvalidInput("split", f"unknown split {split!r}; allowed: {', '.join(SPLITS)}")
    try:
        checked = ImportRow.model_validate_json(text)
    except ValidationError as exc:
        first, *more = validation_fields(exc.errors())
        problem = first["msg"] + (f" (and {len(more)} more)" if more else "")
        raise InvalidInput(where(first["loc"]), problem, first.get("allowed")) from None
    image = None
    if checked.image:
        image = store_image_file(settings, resolve_inside(checked.image, roots), trusted=trusted)
    return checked, image


def check_row(
    line_no: int,
    row: ImportRow,
    image: StoredImage | None,
    domain: Domain,
    session: Session,
    settings: Settings,
) -> SceneRow:
    """The domain's checks of a bounded row: known task, a valid scene, choices that parse."""
    split = row.split or "pool"
    try:
        validated = validate_scene(
            domain,
            [o.model_dump(by_alias=True) for o in row.scene.objects],
            row.scene.agent.model_dump() if row.scene.agent is not None else None,
        )
    except SceneError as exc:
        raise InvalidInput(f"scene.{exc.path}", exc.problem) from None
    task, choices, plan = row.task, row.choices, row.plan
    if task is not None:
        task_row = get_task(session, task)
        aog = aog_for_version(session, current_version(session, task_row))
        if choices is not None:
            try:
                computed, feasible = plan_of(aog, choices)
            except ChoiceError as exc:
                raise InvalidInput("choices", str(exc)) from None
            if plan is not None and list(plan) != computed:
                raise InvalidInput(
                    "plan", f"{plan} is not the plan of choices {choices}: {computed}"
                )
            if row.feasible is not None and row.feasible != feasible:
                raise InvalidInput("feasible", f"is {row.feasible} but the plan says {feasible}")
        elif plan is not None:
            try:
                choices = aog.choices_for_plan(plan)
            except (PlanError, ValueError) as exc:
                raise InvalidInput("plan", str(exc)) from None
    elif choices is not None or plan is not None:
        raise InvalidInput("task", "a row with choices or a plan needs its task")
    elif split != "pool":
        raise InvalidInput("task", f"a {split} row needs its task (only pool rows may omit it)")
    external_id = str(row.id) if row.id is not None else None
    return SceneRow(
        line=line_no,
        external_id=external_id,
        split=split,
        task=task,
        scene=validated.to_dict(),
        choices=list(choices) if choices is not None else None,
        plan=plan,
        source=row.source or "import",
        name=row.name or external_id or "",
        annotator=row.annotator or "",
        comment=row.comment or "",
        image=image,
        scene_version=row.scene_version,
        annotation_version=row.annotation_version,
        image_file=settings.data_dir / image[0] if image else None,
    )


@dataclass(frozen=True)
class ImportRules:
    """How an import follows the API's rules when an API client sends it (POST
    /api/import/jsonl). The operator's own imports (`aogplan data import`, the demo seed) keep
    the defaults: the file's annotators, and re-imports that update what they name."""

    # The name an annotation is filed under, given the one the row names
    # (app.security.enforce.recorded_as: a signed-in person is always themselves).
    recorded_as: Callable[[str], str] | None = None
    # A row that changes a stored scene or annotation must carry the version it was read at
    # (`scene_version`, `annotation_version`, as exports write them), like PATCH and PUT.
    require_versions: bool = False


def _check_version(what: str, field: str, current: int, given: int | None) -> None:
    if given != current:
        raise InvalidInput(
            field,
            f"{what} exists at version {current}"
            + (f", not {given}" if given is not None else "")
            + f": export it again and import the row with its {field}, or leave it out",
        )


def apply_row(
    session: Session,
    domain: Domain,
    row: SceneRow,
    report: ImportReport,
    rules: ImportRules = ImportRules(),  # noqa: B008 - frozen, never mutated
) -> None:
    if row.image is not None:
        if row.image_file is None:
            raise RuntimeError(f"row {row.line}: an image without its local file")
        # In the row's transaction: the scene never refers to bytes the store lacks.
        blobs.put_file(session, row.image_file, kind="image")
    scene = None
    if row.external_id is not None:
        scene = session.scalars(select(Scene).where(Scene.external_id == row.external_id)).first()
    image, width, height = row.image if row.image else (None, None, None)
    if scene is None:
        scene = create_scene(
            session,
            domain,
            objects=row.scene["objects"],
            agent=row.scene["agent"],
            name=row.name,
            split=row.split,
            source=row.source,
            task=row.task,
            image=image,
            width=width,
            height=height,
            external_id=row.external_id,
        )
        report.created += 1
    else:
        # A row without a task says nothing about the scene's task: keep it.
        task = row.task or (scene.task.name if scene.task else None)
        same = (
            scene_payload(scene) == row.scene
            and scene.split == row.split
            and (scene.task.name if scene.task else None) == task
        )
        if not same and rules.require_versions:
            _check_version(
                f"scene {row.external_id!r}", "scene_version", scene.version, row.scene_version
            )
        if not same:
            update_scene(
                session,
                domain,
                scene.id,
                expected_version=scene.version,
                objects=row.scene["objects"],
                agent=row.scene["agent"],
                split=row.split,
                task=task,
            )
        if image is not None and scene.image != image:
            scene.image, scene.width, scene.height = image, width, height
            same = False
        if same:
            report.unchanged += 1
        else:
            report.updated += 1
    if row.choices is None:
        return
    task_row = get_task(session, row.task)  # type: ignore[arg-type]
    existing = find_annotation(session, scene.id, task_row.id)
    if existing is not None and list(existing.choices) == row.choices:
        return
    if existing is not None and rules.require_versions:
        what = f"the annotation of scene {row.external_id!r} for {row.task!r}"
        _check_version(what, "annotation_version", existing.version, row.annotation_version)
    annotator = row.annotator or ("oracle" if row.source == "synthetic" else "")
    if rules.recorded_as is not None:
        annotator = rules.recorded_as(row.annotator)
    save_annotation(
        session,
        scene_id=scene.id,
        task=row.task,  # type: ignore[arg-type]
        choices=row.choices,
        annotator=annotator,
        comment=row.comment,
        source=ANNOTATION_SOURCE.get(row.source, "import"),
        expected_version=existing.version if existing else None,
    )
    report.annotations += 1


def import_jsonl(
    database: Database,
    settings: Settings,
    lines: Iterable[str],
    *,
    base_dir: Path | None = None,
    trusted_images: bool = False,
    rules: ImportRules = ImportRules(),  # noqa: B008 - frozen, never mutated
) -> ImportReport:
    """Import rows (see the module docstring); `base_dir` is where relative image paths start
    (and the only folder they may name); `rules` those an API client's import follows."""
    report = ImportReport()
    roots = [base_dir] if base_dir is not None else []
    chunk: list[tuple[int, str]] = []

    def flush() -> None:
        read: list[tuple[int, ImportRow, StoredImage | None]] = []
        for line_no, text in chunk:
            try:
                read.append((line_no, *read_row(text, settings, roots, trusted_images)))
            except ValueError as exc:
                report.rejected.append(Rejected(line_no, _reason(exc)))
        # Only the domain's checks and the writes hold the write lock.
        with database.transaction() as session:
            domain = current_domain(session)
            for line_no, checked, image in read:
                savepoint = session.begin_nested()
                try:
                    row = check_row(line_no, checked, image, domain, session, settings)
                    apply_row(session, domain, row, report, rules)
                    savepoint.commit()
                except ValueError as exc:
                    savepoint.rollback()
                    report.rejected.append(Rejected(line_no, _reason(exc)))
        chunk.clear()

    for line_no, text in enumerate(lines, 1):
        if text.strip():
            chunk.append((line_no, text))
        if len(chunk) >= CHUNK_ROWS:
            flush()
    if chunk:
        flush()
    report.rejected.sort(key=lambda r: r.row)  # type: ignore[arg-type,return-value]
    return report


def _reason(exc: ValueError) -> str:
    if isinstance(exc, InvalidInput) and exc.path:
        return f"{exc.path}: {exc.problem}"
    return str(exc)


def import_jsonl_file(
    database: Database, settings: Settings, path: Path, **options: Any
) -> ImportReport:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    with path.open(encoding="utf-8") as f:
        return import_jsonl(database, settings, f, base_dir=path.parent, **options)
