"""/api/tasks: the domain's tasks, each with its current AOG as JSON and its or-nodes in order."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends
from sqlalchemy import func, select

from app.deps import ReadSessionDep, require
from app.errors import ApiError
from app.models import Annotation, GeneratedSample, Task
from app.schemas import ErrorResponse, TaskDetail, TasksPublic
from app.storage import domain as stored

router = APIRouter(prefix="/api/tasks", tags=["tasks"], dependencies=[Depends(require("read"))])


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


@router.get("", response_model=TasksPublic)
def list_tasks(session: ReadSessionDep) -> dict[str, Any]:
    """Every task, by task number, with its annotation and generated-sample counts."""
    annotations, samples = _counts(session, Annotation), _counts(session, GeneratedSample)
    data = [_task_public(t, annotations, samples) for t in stored.list_tasks(session)]
    return {"data": data, "count": len(data)}


@router.get(
    "/{name}",
    response_model=TaskDetail,
    responses={404: {"model": ErrorResponse, "description": "Unknown task (lists the known)."}},
)
def get_task(name: str, session: ReadSessionDep) -> dict[str, Any]:
    """One task: its AOG (current version) as JSON, its or-nodes in depth-first order."""
    task = session.scalars(select(Task).where(Task.name == name)).first()
    if task is None:
        names = list(session.scalars(select(Task.name).order_by(Task.index)))
        raise ApiError(
            404,
            f"unknown task {name!r}; allowed: {', '.join(names)}",
            fields=[{"loc": ["path", "name"], "msg": "unknown task", "allowed": names}],
        )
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
