"""The domain's editing pages (admins: the `domain` permission): a task's AOG in the text
notation with live checking (/tasks/new, /tasks/{name}/edit) and the vocabulary
(/vocabulary). They read here and save through the JSON API (/api/tasks, /api/domain)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import HTMLResponse

from app.deps import DomainDep, ReadSessionDep, require
from app.routes.pages.common import annotation_count, not_found, task_by_name
from app.storage import domain as stored
from app.storage.task_changes import stored_macros
from app.templating import render
from ml.domain.aog_text import graph_text

router = APIRouter()
DomainPage = [Depends(require("domain"))]

NEW_TASK_TEXT = """# Macros of the other tasks may be used as they are (Task, and the domain's own).
Task(A[ ])
"""


def _macro_names(session: Any) -> list[str]:
    return sorted(m.name for m in stored_macros(session))


@router.get("/tasks/new", response_class=HTMLResponse, dependencies=DomainPage)
def new_task_page(request: Request, session: ReadSessionDep, domain: DomainDep) -> HTMLResponse:
    """A new task: name, title, seen, and its AOG text, checked as it is typed."""
    index = max((t.index for t in stored.list_tasks(session)), default=0) + 1
    return render(
        request,
        "task_edit.html",
        {
            "active_nav": "tasks",
            "task": None,
            "page_data": {
                "mode": "new",
                "text": NEW_TASK_TEXT,
                "index": index,
                "macros": _macro_names(session),
                "vocabulary": domain.vocabulary.to_dict(),
            },
        },
    )


@router.get("/tasks/{task_name}/edit", response_class=HTMLResponse, dependencies=DomainPage)
def edit_task_page(
    request: Request, task_name: str, session: ReadSessionDep, domain: DomainDep
) -> HTMLResponse:
    """A new version of a task's AOG, from the text of its current one."""
    task = task_by_name(session, task_name)
    if task is None:
        return not_found(request, f"task {task_name!r}")
    version = stored.current_version(session, task)
    text = version.definition.get("text") or graph_text(version.definition["aog"])
    n_annotations = annotation_count(session, task)
    return render(
        request,
        "task_edit.html",
        {
            "active_nav": "tasks",
            "task": task,
            "page_data": {
                "mode": "edit",
                "name": task.name,
                "title": task.title,
                "seen": task.seen,
                "index": task.index,
                "version": task.current_version,
                "text": text,
                "annotations": n_annotations,
                "macros": _macro_names(session),
                "vocabulary": domain.vocabulary.to_dict(),
            },
        },
    )


@router.get("/vocabulary", response_class=HTMLResponse, dependencies=DomainPage)
def vocabulary_page(request: Request, session: ReadSessionDep) -> HTMLResponse:
    """The vocabulary: actions, objects, scene classes with their attributes; it may grow."""
    row = stored.domain_row(session)
    return render(
        request,
        "vocabulary.html",
        {
            "active_nav": "tasks",
            "domain_name": row.name,
            "vocabulary": row.definition["vocabulary"],
            "page_data": {"vocabulary": row.definition["vocabulary"]},
        },
    )
