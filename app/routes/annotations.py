"""/api/annotations: the or-node choices a person made for a (scene, task), validated against
the task's current AOG; every response carries the plan those choices yield. Saving over an
existing annotation needs the version it was read at (else 409 with the current one).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request

from app.deps import DomainDep, ReadSessionDep, SessionDep, require
from app.errors import ApiError, invalid
from app.schemas import (
    AnnotationCreate,
    AnnotationPublic,
    AnnotationsPublic,
    AnnotationUpdate,
    ErrorResponse,
    IdPath,
    IdQuery,
    Limit,
    Offset,
    Split,
    VersionQuery,
)
from app.security.enforce import recorded_as, recorded_as_caller
from app.security.principal import Principal
from app.storage import annotations as stored
from app.storage import deletions

router = APIRouter(prefix="/api/annotations", tags=["annotations"])

NOT_FOUND = {404: {"model": ErrorResponse, "description": "No annotation with that id."}}
WRITE_ERRORS: dict[int | str, dict[str, Any]] = {
    409: {"model": ErrorResponse, "description": "Stale version: `detail.current`."},
    422: {
        "model": ErrorResponse,
        "description": "Choices that are not a parse of the task's AOG (names the or-node and "
        "the allowed branches), an unknown task, or a plan no parse yields.",
    },
}


def _check_task(domain: Any, task: str, loc: list[str | int]) -> None:
    if task not in domain.tasks:
        raise invalid(loc, f"unknown task {task!r}", list(domain.task_names))


@router.post(
    "",
    status_code=201,
    response_model=AnnotationPublic,
    dependencies=[Depends(require("annotate"))],
    responses={404: {"model": ErrorResponse}, **WRITE_ERRORS},
)
def save_annotation(
    body: AnnotationCreate, session: SessionDep, domain: DomainDep, request: Request
) -> Any:
    """Create the annotation of (scene, task), or update it when `version` is given."""
    _check_task(domain, body.task, ["body", "task"])
    annotation = stored.save_annotation(
        session,
        scene_id=body.scene_id,
        task=body.task,
        choices=body.choices,
        plan=body.plan,
        annotator=recorded_as(request, body.annotator) or "",
        comment=body.comment,
        source="human",
        expected_version=body.version,
    )
    return stored.annotation_public(annotation)


@router.put(
    "/{annotation_id}",
    response_model=AnnotationPublic,
    dependencies=[Depends(require("annotate"))],
    responses={**NOT_FOUND, **WRITE_ERRORS},
)
def update_annotation(
    annotation_id: IdPath, body: AnnotationUpdate, session: SessionDep, request: Request
) -> Any:
    """Change an annotation's choices (or plan) and comment; `version` must be the one read."""
    current = stored.get_annotation(session, annotation_id)
    choices = body.choices
    if choices is None and body.plan is None:
        choices = list(current.choices)
    annotation = stored.save_annotation(
        session,
        scene_id=current.scene_id,
        task=current.task.name,
        choices=choices,
        plan=body.plan,
        annotator=recorded_as(request, body.annotator) or current.annotator,
        comment=body.comment if body.comment is not None else current.comment,
        source=current.source,
        expected_version=body.version,
    )
    return stored.annotation_public(annotation)


@router.get("", response_model=AnnotationsPublic, dependencies=[Depends(require("read"))])
def list_annotations(
    session: ReadSessionDep,
    domain: DomainDep,
    task: Annotated[str | None, Query(max_length=64)] = None,
    scene_id: Annotated[IdQuery | None, Query()] = None,
    split: Split | None = None,
    annotator: Annotated[str | None, Query(max_length=300)] = None,
    limit: Limit = 50,
    offset: Offset = 0,
) -> dict[str, Any]:
    """Annotations, filtered by task, scene, split and annotator; paginated."""
    if task is not None:
        _check_task(domain, task, ["query", "task"])
    rows, count = stored.list_annotations(
        session,
        task=task,
        scene_id=scene_id,
        split=split,
        annotator=annotator,
        limit=limit,
        offset=offset,
    )
    return {"data": [stored.annotation_public(a) for a in rows], "count": count}


@router.get(
    "/{annotation_id}",
    response_model=AnnotationPublic,
    dependencies=[Depends(require("read"))],
    responses=NOT_FOUND,
)
def get_annotation(annotation_id: IdPath, session: ReadSessionDep) -> Any:
    """One annotation with its choices, plan and AOG version."""
    return stored.annotation_public(stored.get_annotation(session, annotation_id))


@router.delete(
    "/{annotation_id}",
    status_code=204,
    responses={
        **NOT_FOUND,
        403: {"model": ErrorResponse, "description": "Someone else's, without `review`."},
        409: WRITE_ERRORS[409],
    },
)
def delete_annotation(
    # First: the permission is checked before the write session is opened.
    caller: Annotated[Principal, Depends(require("annotate"))],
    annotation_id: IdPath,
    session: SessionDep,
    version: Annotated[VersionQuery, Query(description="The version read (else 409).")],
) -> None:
    """Delete an annotation: one's own, or anyone's with the `review` permission. The deleted
    row is kept in the deletions log (GET /api/deletions)."""
    who = recorded_as_caller(caller)
    annotation = stored.get_annotation(session, annotation_id)
    if annotation.annotator != who and "review" not in getattr(caller, "permissions", ()):
        raise ApiError(
            403,
            f"annotation {annotation_id} is {annotation.annotator!r}'s; deleting someone "
            "else's annotation needs the 'review' permission",
            detail={"permission": "review", "annotator": annotation.annotator},
        )
    deletions.delete_annotation(session, annotation_id, expected_version=version, by=who)
