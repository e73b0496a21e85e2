"""/api/import and /api/export: scenes and annotations as JSONL (the format `aogplan data
build` writes), and object boxes from COCO JSON. The storage layer does the work
(app.storage.transfer, app.storage.coco); these routes take the uploads and return its report:
what was created, updated or left alone, and every rejected row with its reason.
"""

from __future__ import annotations

import contextlib
import json
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, Query, Request, UploadFile
from fastapi.responses import StreamingResponse

from app.deps import DatabaseDep, SettingsDep, require
from app.errors import invalid
from app.schemas import ErrorResponse, ImportReportPublic, Split
from app.security.enforce import recorded_as
from app.storage import coco, export, transfer

router = APIRouter(tags=["import/export"])

MAX_IMAGES = 5000
# What an uploaded image may be called once stored for the import (its bare name only).
SAFE_NAME = re.compile(r"^[A-Za-z0-9._-]{1,200}$")

ERRORS: dict[int | str, dict[str, Any]] = {
    413: {"model": ErrorResponse, "description": "The upload is over the size limit."},
    422: {"model": ErrorResponse, "description": "Not JSONL / COCO JSON, or a bad field."},
}


@contextlib.contextmanager
def _staged_images(images: list[UploadFile]) -> Iterator[Path]:
    """The uploaded images in a temporary folder as `images/<name>` (where rows point)."""
    if len(images) > MAX_IMAGES:
        raise invalid(["body", "images"], f"at most {MAX_IMAGES} images per import")
    with tempfile.TemporaryDirectory(prefix="aogplan-import-") as folder:
        root = Path(folder)
        (root / "images").mkdir()
        for i, upload in enumerate(images):
            name = Path(upload.filename or "").name
            if not SAFE_NAME.match(name) or name.startswith("."):
                raise invalid(
                    ["body", "images", i],
                    f"file name {upload.filename!r}: use letters, digits, '.', '_' and '-'",
                )
            (root / "images" / name).write_bytes(upload.file.read())
        yield root


def _text_of(upload: UploadFile, what: str) -> str:
    try:
        return upload.file.read().decode("utf-8")
    except UnicodeDecodeError:
        raise invalid(["body", "file"], f"the {what} file is not UTF-8 text") from None


@router.post(
    "/api/import/jsonl",
    response_model=ImportReportPublic,
    dependencies=[Depends(require("annotate"))],
    responses=ERRORS,
)
def import_jsonl(
    request: Request,
    database: DatabaseDep,
    settings: SettingsDep,
    file: Annotated[UploadFile, File(description="JSONL: one scene (+ annotation) per line.")],
    images: Annotated[
        list[UploadFile], File(description="The images the rows name (`images/<name>`).")
    ] = [],  # noqa: B006 - FastAPI reads the default, never mutates it
) -> dict[str, Any]:
    """Import scenes and annotations; rows that fail are reported, the others imported.

    The API's rules hold: annotations are filed under the caller (a signed-in person is
    always themselves), and a row that changes a stored scene or annotation needs the
    `scene_version` / `annotation_version` an export gave it."""
    text = _text_of(file, "JSONL")
    rules = transfer.ImportRules(
        recorded_as=lambda claimed: recorded_as(request, claimed) or "",
        require_versions=True,
    )
    with _staged_images(images) as base:
        report = transfer.import_jsonl(
            database,
            settings,
            text.splitlines(),
            base_dir=base,
            trusted_images=False,
            rules=rules,
        )
    return report.to_dict()


@router.post(
    "/api/import/coco",
    response_model=ImportReportPublic,
    dependencies=[Depends(require("annotate"))],
    responses=ERRORS,
)
def import_coco(
    database: DatabaseDep,
    settings: SettingsDep,
    file: Annotated[UploadFile, File(description="COCO JSON: images, categories, annotations.")],
    split: Annotated[Split, Form()] = "pool",
    images: Annotated[
        list[UploadFile], File(description="The images the file names (by `file_name`).")
    ] = [],  # noqa: B006
) -> dict[str, Any]:
    """Import object boxes from COCO JSON: one scene per image, boxes normalized."""
    try:
        data = json.loads(_text_of(file, "COCO"))
    except json.JSONDecodeError as exc:
        raise invalid(["body", "file"], f"not JSON: {exc}") from None
    with _staged_images(images) as base:
        report = coco.import_coco(database, settings, data, split=split, images_dir=base / "images")
    return report.to_dict()


@router.get(
    "/api/export.jsonl",
    response_class=StreamingResponse,
    dependencies=[Depends(require("read"))],
    responses={200: {"content": {"application/x-ndjson": {}}, "description": "JSONL rows."}},
)
def export_jsonl(
    database: DatabaseDep,
    split: Annotated[list[Split] | None, Query(description="Only these splits.")] = None,
) -> StreamingResponse:
    """Every scene and annotation as JSONL (the import format), streamed."""

    def rows() -> Iterator[str]:
        with database.transaction(readonly=True) as session:
            for row in export.export_rows(session, splits=split or None):
                yield json.dumps(row) + "\n"

    return StreamingResponse(
        rows(),
        media_type="application/x-ndjson",
        headers={"Content-Disposition": 'attachment; filename="aogplan-export.jsonl"'},
    )
