"""/api/domain: the installed domain, checking AOG text and vocabularies, extending the vocabulary.

Admin only (the `domain` permission). A change is one transaction: refused, it stores nothing.
Adding or editing tasks is /api/tasks (app/routes/tasks.py).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request

from app.deps import ReadSessionDep, SessionDep, require
from app.errors import ApiError
from app.models import Annotation, GeneratedSample
from app.routes.domain_common import apply_domain, problems_error
from app.routes.tasks import _counts, _task_public
from app.schemas import (
    DomainPublic,
    DomainValidate,
    DomainValidation,
    ErrorResponse,
    VocabularyUpdate,
)
from app.storage import domain as stored
from app.storage import domain_changes, task_changes
from ml.domain.validate import Problem, check_task_text, check_vocabulary_data
from ml.domain.vocabulary import Vocabulary

router = APIRouter(prefix="/api/domain", tags=["domain"], dependencies=[Depends(require("domain"))])

ERRORS: dict[int | str, dict[str, Any]] = {
    409: {"model": ErrorResponse, "description": "Refused: it removes what stored data uses."},
    422: {"model": ErrorResponse, "description": "Problems, each with its line and column."},
}


def domain_public(session: Any) -> dict[str, Any]:
    row = stored.domain_row(session)
    annotations = _counts(session, Annotation)
    samples = _counts(session, GeneratedSample)
    return {
        "name": row.name,
        "domain_hash": row.domain_hash,
        "vocabulary": row.definition["vocabulary"],
        "tasks": [_task_public(t, annotations, samples) for t in stored.list_tasks(session)],
    }


@router.get("", response_model=DomainPublic)
def get_domain(session: ReadSessionDep) -> dict[str, Any]:
    """The installed domain: its name, hash, vocabulary and tasks."""
    return domain_public(session)


@router.post("/validate", response_model=DomainValidation, responses=ERRORS)
def validate(body: DomainValidate, session: ReadSessionDep) -> dict[str, Any]:
    """Check AOG text (against the stored vocabulary, or the one sent) or a vocabulary: every
    problem with its line and column. Stores nothing."""
    if body.aog is None and body.vocabulary is None:
        raise ApiError(422, "send `aog` (AOG text), `vocabulary`, or both")
    problems: list[Problem] = []
    vocabulary = stored.current_domain(session).vocabulary
    if body.vocabulary is not None:
        problems = check_vocabulary_data(body.vocabulary, "vocabulary")
        if not problems:
            vocabulary = Vocabulary.from_dict(body.vocabulary)
    answer: dict[str, Any] = {"valid": not problems, "problems": problems}
    if body.aog is not None and not problems:
        name, index, title, seen = body.task or "new_task", 9999, "new task", False
        if body.task is not None:
            task = stored.get_task(session, body.task)
            index, title, seen = task.index, task.title, task.seen
        parsed, problems = check_task_text(
            body.aog,
            vocabulary,
            name=name,
            index=index,
            title=title,
            seen=seen,
            library=task_changes.stored_macros(session),
        )
        answer.update(valid=not problems, problems=problems)
        if parsed is not None:
            answer["parses"] = len(parsed.aog.parses())
            answer["aog"] = parsed.aog.to_dict()
            if body.task is not None:
                answer["annotations"] = task_changes.carried_over(session, body.task, parsed.aog)
    answer["problems"] = [p.to_dict() for p in answer["problems"]]
    return answer


@router.put("/vocabulary", response_model=DomainPublic, responses=ERRORS)
def put_vocabulary(body: VocabularyUpdate, session: SessionDep, request: Request) -> dict[str, Any]:
    """Replace the vocabulary with one that keeps everything stored data uses: add actions,
    objects, classes, attributes and values. Models must be retrained afterwards."""
    data = body.model_dump()
    problems = check_vocabulary_data(data, "vocabulary")
    if problems:
        raise problems_error(problems, "vocabulary")
    try:
        domain_changes.replace_vocabulary(session, data)
    except domain_changes.Refused as exc:
        raise ApiError(409, str(exc)) from None
    except ValueError as exc:  # a stored AOG uses what the new vocabulary lacks
        raise ApiError(409, f"the stored task graphs need it: {exc}") from None
    apply_domain(request, session)
    return domain_public(session)
