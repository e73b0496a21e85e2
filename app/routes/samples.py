"""/api/samples: what the AOG-LSTM generated for pool scenes, in the review queue's order
(`rank`: priority by default, uncertainty, disagreement, coverage, random), each with the
reasons it is there, and their review (accept; correct with the right choices, which become
an annotation; reject).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request

from app import registry
from app.deps import DomainDep, ReadSessionDep, SessionDep, require
from app.errors import invalid
from app.models import Annotation
from app.schemas import (
    MAX_INT,
    ErrorResponse,
    IdPath,
    Limit,
    Offset,
    Ranking,
    ReviewState,
    SampleReview,
    SampleReviewed,
    SamplesPublic,
)
from app.security.enforce import recorded_as
from app.storage import annotations as stored_annotations
from app.storage import samples as stored

router = APIRouter(prefix="/api/samples", tags=["samples"])

NOT_FOUND = {404: {"model": ErrorResponse, "description": "No sample with that id."}}


@router.get(
    "",
    response_model=SamplesPublic,
    dependencies=[Depends(require("read"))],
    responses={404: {"model": ErrorResponse, "description": "No such model version (`model`)."}},
)
def list_samples(
    session: ReadSessionDep,
    domain: DomainDep,
    task: Annotated[str | None, Query(max_length=64)] = None,
    review_state: ReviewState | None = None,
    model: Annotated[
        int | None,
        Query(ge=1, le=MAX_INT, description="The aog_lstm version that generated them."),
    ] = None,
    rank: Annotated[
        Ranking,
        Query(
            description="The queue's order: `priority` (labels the annotations do not "
            "support first: a committee disputes it, the plan uses an object in a new state, "
            "a decision no annotation made in that state), `uncertainty`, `disagreement` (a "
            "committee or the Action-LSTM parses it otherwise), `coverage` (a fact no "
            "annotation of the task holds), `random`."
        ),
    ] = "priority",
    limit: Limit = 50,
    offset: Offset = 0,
) -> dict[str, Any]:
    """Generated samples in the review queue's order (`rank`); filters: task, state, model."""
    if task is not None and task not in domain.tasks:
        raise invalid(["query", "task"], f"unknown task {task!r}", list(domain.task_names))
    model_version_id = None
    if model is not None:
        model_version_id = registry.get_version(session, "aog_lstm", model).id
    rows, count = stored.list_samples(
        session,
        task=task,
        review_state=review_state,
        model_version_id=model_version_id,
        rank=rank,
        limit=limit,
        offset=offset,
    )
    return {"data": [stored.sample_public(s) for s in rows], "count": count}


@router.get(
    "/{sample_id}",
    response_model=SampleReviewed,
    dependencies=[Depends(require("read"))],
    responses=NOT_FOUND,
)
def get_sample(sample_id: IdPath, session: ReadSessionDep) -> dict[str, Any]:
    """One sample: its parse (choices and every or-node distribution), plan and review."""
    return _with_annotation(session, stored.get_sample(session, sample_id))


@router.post(
    "/{sample_id}/review",
    response_model=SampleReviewed,
    dependencies=[Depends(require("review"))],
    responses={
        **NOT_FOUND,
        409: {"model": ErrorResponse, "description": "Reviewed already: send its `version`."},
        422: {"model": ErrorResponse, "description": "Choices that are not a parse."},
    },
)
def review_sample(
    sample_id: IdPath, body: SampleReview, session: SessionDep, request: Request
) -> dict[str, Any]:
    """Accept, correct (`choices`: they become an annotation) or reject a sample."""
    sample = stored.review_sample(
        session,
        sample_id,
        body.action,
        reviewer=recorded_as(request, body.reviewer) or "",
        choices=body.choices,
        comment=body.comment,
        expected_version=body.version,
    )
    return _with_annotation(session, sample)


def _with_annotation(session: Any, sample: Any) -> dict[str, Any]:
    body = stored.sample_public(sample)
    annotation = session.get(Annotation, sample.annotation_id) if sample.annotation_id else None
    body["annotation"] = (
        stored_annotations.annotation_public(annotation) if annotation is not None else None
    )
    return body
