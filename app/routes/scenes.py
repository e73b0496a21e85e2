"""/api/scenes: scenes (an image and what is in it), created from JSON or an image upload,
listed with filters, and edited with an optimistic `version` (a stale edit gets 409 with the
scene as it is now, so nothing is overwritten silently).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Depends, File, Form, Query, UploadFile
from fastapi.responses import FileResponse
from pydantic import ValidationError

from app import uploads
from app.deps import DomainDep, ReadSessionDep, SessionDep, SettingsDep, require
from app.errors import ApiError, invalid, scene_error, validation_fields
from app.models import Scene
from app.schemas import (
    ErrorResponse,
    IdPath,
    Limit,
    Offset,
    SceneCreate,
    SceneIn,
    ScenePublic,
    SceneSort,
    ScenesPublic,
    SceneUpdate,
    Split,
    VersionQuery,
)
from app.security.enforce import recorded_as_caller
from app.security.principal import Principal
from app.storage import blobs, deletions
from app.storage import scenes as stored
from app.storage.errors import NotFound
from ml.domain.errors import SceneError

router = APIRouter(prefix="/api/scenes", tags=["scenes"])

NOT_FOUND = {404: {"model": ErrorResponse, "description": "No scene with that id."}}
CONFLICT = {409: {"model": ErrorResponse, "description": "Stale version: `detail.current`."}}


@contextlib.contextmanager
def scene_errors_at(prefix: list[str | int]) -> Iterator[None]:
    """The domain's scene errors located under `prefix` (a scene's fields are top-level)."""
    try:
        yield
    except SceneError as exc:
        raise scene_error(exc, prefix) from None


def scene_public(scene: Scene) -> dict[str, Any]:
    body = stored.scene_public(scene)
    body.pop("image", None)
    body["image_url"] = f"/api/scenes/{scene.id}/image" if scene.image else None
    return body


@router.post(
    "",
    status_code=201,
    response_model=ScenePublic,
    dependencies=[Depends(require("annotate"))],
    responses={422: {"model": ErrorResponse}},
)
def create_scene(body: SceneCreate, session: SessionDep, domain: DomainDep) -> dict[str, Any]:
    """Create a scene from its objects (a detector's output, say), without an image."""
    with scene_errors_at(["body"]):
        scene = stored.create_scene(
            session,
            domain,
            objects=[o.model_dump(by_alias=True) for o in body.objects],
            agent=body.agent.model_dump() if body.agent else None,
            name=body.name,
            split=body.split,
            source="api",
            task=body.task,
        )
    return scene_public(scene)


@router.post(
    "/upload",
    status_code=201,
    response_model=ScenePublic,
    dependencies=[Depends(require("annotate"))],
    responses={413: {"model": ErrorResponse}, 415: {"model": ErrorResponse}, 422: {}},
)
def upload_scene(
    session: SessionDep,
    domain: DomainDep,
    settings: SettingsDep,
    image: Annotated[UploadFile, File(description="PNG, JPEG or WebP.")],
    name: Annotated[str, Form(max_length=300)] = "",
    split: Annotated[Split, Form()] = "pool",
    task: Annotated[str | None, Form(max_length=64)] = None,
    scene: Annotated[
        str | None,
        Form(max_length=200_000, description='JSON: {"objects": [...], "agent": {...}}.'),
    ] = None,
) -> dict[str, Any]:
    """Create a scene from an image upload (multipart), with its objects if already known."""
    objects: list[dict[str, Any]] = []
    agent = None
    if scene:
        try:
            parsed = SceneIn.model_validate(json.loads(scene))
        except json.JSONDecodeError as exc:
            raise invalid(["body", "scene"], f"not JSON: {exc}") from None
        except ValidationError as exc:
            fields = validation_fields(
                [{**e, "loc": ("body", "scene", *e["loc"])} for e in exc.errors()]
            )
            raise ApiError(422, fields[0]["msg"], fields=fields) from None
        objects = [o.model_dump(by_alias=True) for o in parsed.objects]
        agent = parsed.agent.model_dump() if parsed.agent else None
    path, width, height = store_image(settings.data_dir, settings.images_dir, image)
    # In this request's transaction: the scene never refers to bytes the shared store lacks.
    blobs.put_file(session, settings.data_dir / path, kind="image")
    row = stored.create_scene(
        session,
        domain,
        objects=objects,
        agent=agent,
        name=name or uploads.display_name(image.filename),
        split=split,
        source="upload",
        task=task or None,
        image=path,
        width=width,
        height=height,
    )
    return scene_public(row)


def store_image(data_dir: Path, images_dir: Path, upload: UploadFile) -> tuple[str, int, int]:
    """Check an uploaded image by its bytes, re-encode it (no metadata) under its hash.

    app.uploads does the checking (type from the bytes, size and pixel limits before decoding,
    re-encoding); returns the path relative to the data directory, and the pixel size.
    """
    try:
        uploads.check_filename(upload.filename)
        path, image = uploads.store_image(upload.file.read(uploads.MAX_IMAGE_BYTES + 1), images_dir)
    except uploads.UploadRejected as exc:
        raise ApiError(
            exc.status, exc.message, fields=[{"loc": ["body", "image"], "msg": exc.message}]
        ) from None
    return str(path.relative_to(data_dir)), image.width, image.height


@router.get("", response_model=ScenesPublic, dependencies=[Depends(require("read"))])
def list_scenes(
    session: ReadSessionDep,
    domain: DomainDep,
    split: Split | None = None,
    task: Annotated[str | None, Query(max_length=64)] = None,
    source: Annotated[str | None, Query(max_length=50)] = None,
    annotated: bool | None = None,
    sort: SceneSort = "id",
    limit: Limit = 50,
    offset: Offset = 0,
) -> dict[str, Any]:
    """Scenes, filtered by split, task, source and whether they are annotated; paginated."""
    if task is not None and task not in domain.tasks:
        raise invalid(["query", "task"], f"unknown task {task!r}", list(domain.task_names))
    scenes, count = stored.list_scenes(
        session,
        split=split,
        task=task,
        source=source,
        annotated=annotated,
        sort=sort,
        limit=limit,
        offset=offset,
    )
    return {"data": [scene_public(s) for s in scenes], "count": count}


@router.get(
    "/{scene_id}",
    response_model=ScenePublic,
    dependencies=[Depends(require("read"))],
    responses=NOT_FOUND,
)
def get_scene(scene_id: IdPath, session: ReadSessionDep) -> dict[str, Any]:
    """One scene with its objects and version."""
    return scene_public(stored.get_scene(session, scene_id))


@router.get(
    "/{scene_id}/image",
    response_class=FileResponse,
    dependencies=[Depends(require("read"))],
    responses={**NOT_FOUND, 200: {"content": {"image/png": {}, "image/jpeg": {}}}},
)
def get_scene_image(scene_id: IdPath, session: ReadSessionDep, settings: SettingsDep) -> Any:
    """The scene's image, with its type from the stored file and `nosniff`."""
    scene = stored.get_scene(session, scene_id)
    if not scene.image:
        raise NotFound("image of scene", scene_id)
    root = settings.data_dir.resolve()
    path = (root / scene.image).resolve()
    key = blobs.image_key(scene.image)
    if root not in path.parents:
        raise NotFound("image file of scene", scene_id)
    if key is not None:
        # This machine's copy is a cache of the shared store: filled (or repaired) here.
        try:
            blobs.cached_file(session, key, path)
        except blobs.MissingBlob:
            raise NotFound("image file of scene", scene_id) from None
    if not path.is_file():
        raise NotFound("image file of scene", scene_id)
    media = uploads.content_type_for(path)
    return FileResponse(
        path,
        media_type=media,
        headers={"X-Content-Type-Options": "nosniff", "Cache-Control": "private, max-age=3600"},
    )


@router.patch(
    "/{scene_id}",
    response_model=ScenePublic,
    dependencies=[Depends(require("annotate"))],
    responses={**NOT_FOUND, **CONFLICT, 422: {"model": ErrorResponse}},
)
def update_scene(
    scene_id: IdPath, body: SceneUpdate, session: SessionDep, domain: DomainDep
) -> dict[str, Any]:
    """Edit a scene (objects replace all of them); `version` must be the one you read."""
    changes: dict[str, Any] = {}
    if body.objects is not None:
        changes["objects"] = [o.model_dump(by_alias=True) for o in body.objects]
    if body.agent is not None:
        changes["agent"] = body.agent.model_dump()
    if body.name is not None:
        changes["name"] = body.name
    if body.split is not None:
        changes["split"] = body.split
    if "task" in body.model_fields_set:
        changes["task"] = body.task or None
    scene = stored.update_scene(session, domain, scene_id, expected_version=body.version, **changes)
    return scene_public(scene)


@router.delete(
    "/{scene_id}",
    status_code=204,
    responses={**NOT_FOUND, **CONFLICT},
)
def delete_scene(
    # First: the permission is checked before the write session is opened.
    caller: Annotated[Principal, Depends(require("review"))],
    scene_id: IdPath,
    session: SessionDep,
    version: Annotated[VersionQuery, Query(description="The version read (else 409).")],
) -> None:
    """Delete a scene with its objects and everyone's annotations and samples of it (the
    `review` permission: it removes other people's work). The deleted rows are kept in the
    deletions log (GET /api/deletions)."""
    deletions.delete_scene(
        session, scene_id, expected_version=version, by=recorded_as_caller(caller)
    )
