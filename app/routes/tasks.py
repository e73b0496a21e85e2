"""/api/tasks: the domain's tasks, each with its current AOG as JSON and its or-nodes in order.

Adding a task (POST) and a new AOG version of one (PUT) need the `domain` permission (admins).
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from sqlalchemy import func, select

from app.deps import ReadSessionDep, SessionDep, require
from app.errors import ApiError
from app.models import Annotation, GeneratedSample, Task
from app.routes.domain_common import apply_domain, problems_error
from app.schemas import ErrorResponse, TaskCreate, TaskDetail, TaskSaved, TasksPublic, TaskUpdate
from app.storage import domain as stored
from app.storage import task_changes

router = APIRouter(prefix="/api/tasks", tags=["tasks"])


def _counts(session: Any, model: Any) -> dict[int, int]:
    rows = session.execute(select(model.task_id, func.count()).group_by(model.task_id))
    return {task_id: n for task_id, n in rows}


def _task_public(task: Task, annotations: dict[int, int], samples: dict[int, int]) -> dict:
    return {
        "index": task.index,
        "name": task.name,
        "title": task.title,
        "seen": task.seen,
        "version": task.current_version,
        "annotations": annotations.get(task.id, 0),
        "generated_samples": samples.get(task.id, 0),
    }


@router.get("", response_model=TasksPublic, dependencies=[Depends(require("read"))])
def list_tasks(session: ReadSessionDep) -> dict[str, Any]:
    """Every task, by task number, with its annotation and generated-sample counts."""
    annotations, samples = _counts(session, Annotation), _counts(session, GeneratedSample)
    data = [_task_public(t, annotations, samples) for t in stored.list_tasks(session)]
    return {"data": data, "count": len(data)}


@router.get(
    "/{name}",
    response_model=TaskDetail,
    dependencies=[Depends(require("read"))],
    responses={404: {"model": ErrorResponse, "description": "Unknown task (lists the known)."}},
)
def get_task(name: str, session: ReadSessionDep) -> dict[str, Any]:
    """One task: its AOG (current version) as JSON, its or-nodes in depth-first order."""
    return _task_detail(session, _task_or_404(session, name))


def _task_or_404(session: Any, name: str) -> Task:
    task = session.scalars(select(Task).where(Task.name == name)).first()
    if task is None:
        names = list(session.scalars(select(Task.name).order_by(Task.index)))
        raise ApiError(
            404,
            f"unknown task {name!r}; allowed: {', '.join(names)}",
            fields=[{"loc": ["path", "name"], "msg": "unknown task", "allowed": names}],
        )
    return task


def _task_detail(session: Any, task: Task) -> dict[str, Any]:
    aog = stored.aog_for_version(session, stored.current_version(session, task))
    annotations = {task.id: _count_for(session, Annotation, task.id)}
    samples = {task.id: _count_for(session, GeneratedSample, task.id)}
    body = _task_public(task, annotations, samples)
    body["aog"] = aog.to_dict()
    body["or_nodes"] = [
        {
            "index": i,
            "id": aog.nodes[i].id,
            "label": aog.or_node_label(i),
            "branches": [_branch_label(aog, c) for c in aog.nodes[i].children],
        }
        for i in aog.or_node_indices
    ]
    body["parses"] = len(aog.parses())
    return body


def _count_for(session: Any, model: Any, task_id: int) -> int:
    return session.scalar(select(func.count()).where(model.task_id == task_id)) or 0


def _branch_label(aog: Any, index: int) -> str:
    node = aog.nodes[index]
    if node.atomic is not None:
        return str(node.atomic)
    return node.label or node.id


WRITE_ERRORS: dict[int | str, dict[str, Any]] = {
    409: {
        "model": ErrorResponse,
        "description": "The name or number is taken, or a stale version.",
    },
    422: {"model": ErrorResponse, "description": "AOG text problems, each with line and column."},
}
RETRAIN = (
    "models trained before this change no longer match the domain: run the pipeline again "
    "(the AOG-LSTM and the Action-LSTM); until then /plan answers with the models it has"
)


@router.post(
    "",
    response_model=TaskSaved,
    status_code=201,
    responses=WRITE_ERRORS,
    dependencies=[Depends(require("domain"))],
)
def create_task(body: TaskCreate, session: SessionDep, request: Request) -> dict[str, Any]:
    """Add a task from its AOG text. With no annotation it is learnt from its AOG alone: every
    pool scene holding the objects its plans need is paired with it for generation."""
    try:
        task_changes.create_task(
            session,
            name=body.name,
            title=body.title,
            seen=body.seen,
            text=body.aog,
            index=body.index,
        )
    except task_changes.TaskTextInvalid as exc:
        raise problems_error(exc.problems, "aog") from None
    apply_domain(request, session)
    task = _task_or_404(session, body.name)
    none = {"annotations": 0, "carried_over": 0, "not_carried_over": 0}
    return {**_task_detail(session, task), "created": True, "carried": none, "message": RETRAIN}


@router.put(
    "/{name}",
    response_model=TaskSaved,
    responses={**WRITE_ERRORS, 404: {"model": ErrorResponse, "description": "Unknown task."}},
    dependencies=[Depends(require("domain"))],
)
def update_task(
    name: str, body: TaskUpdate, session: SessionDep, request: Request
) -> dict[str, Any]:
    """A new AOG version of the task (send the `version` you edited; another is a 409).
    Annotations stay on their version; training carries over those whose plan the new AOG
    still yields, and the answer says how many it does not."""
    task = _task_or_404(session, name)
    try:
        _, created = task_changes.edit_task(
            session, name, body.aog, body.version, title=body.title, seen=body.seen
        )
    except task_changes.TaskTextInvalid as exc:
        raise problems_error(exc.problems, "aog") from None
    apply_domain(request, session)
    aog = stored.aog_for_version(session, stored.current_version(session, task))
    carried = task_changes.carried_over(session, name, aog)
    message = RETRAIN if created else "the graph is unchanged: no new version"
    if created and carried["not_carried_over"]:
        message = (
            f"{carried['not_carried_over']} of {carried['annotations']} annotations have a plan "
            f"the new AOG does not yield: they stay on their version and training leaves them "
            f"out. {RETRAIN}"
        )
    return {
        **_task_detail(session, task),
        "created": created,
        "carried": carried,
        "message": message,
    }
