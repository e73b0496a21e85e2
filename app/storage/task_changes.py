"""Adding a task from its AOG text and editing one: checked first (every problem named, with
line and column), then stored as a new task version in the caller's transaction; the macros
of the stored tasks' texts may be used as they are. What a new AOG does to a task's
annotations is `carried_over`.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Annotation, Task, TaskVersion
from app.storage.domain import (
    _add_version,
    _hash,
    _memo,
    _refresh_definition,
    current_domain,
    domain_row,
    get_task,
    install_domain,
)
from app.storage.errors import Conflict
from ml.domain.aog import AOG
from ml.domain.domain import Domain
from ml.domain.domain import Task as MlTask
from ml.domain.validate import Problem, check_task_text, macro_library


def stored_macros(session: Session) -> list[Any]:
    """The macros of the stored tasks' texts: a new or edited task may use them as they are."""
    texts = []
    for task in session.scalars(select(Task).order_by(Task.index)):
        text = _current(session, task).definition.get("text")
        if text:
            texts.append(text)
    return macro_library(texts)


def create_task(
    session: Session, *, name: str, title: str, seen: bool, text: str, index: int | None = None
) -> TaskVersion:
    """Add a task from its AOG text (macros, then its graph); TaskTextInvalid, Conflict."""
    row = domain_row(session)
    tasks = list(session.scalars(select(Task).where(Task.domain_id == row.id)))
    if any(t.name == name for t in tasks):
        raise Conflict(f"task {name!r} exists; a new AOG for it is PUT /api/tasks/{name}")
    if index is None:
        index = max((t.index for t in tasks), default=0) + 1
    other = next((t for t in tasks if t.index == index), None)
    if other is not None:
        raise Conflict(f"task number {index} is taken by {other.name!r}")
    domain = current_domain(session)
    parsed = _checked(session, text, name=name, index=index, title=title, seen=seen)
    t = parsed.definition
    new_task = MlTask(t.index, t.name, t.title, t.seen, parsed.aog)
    install_domain(
        session,
        Domain(domain.name, domain.vocabulary, [*domain.tasks.values(), new_task]),
        {t.name: parsed.source},
    )
    _memo(session).clear()
    return _current(session, get_task(session, name))


def _checked(session: Session, text: str, **task: Any) -> Any:
    """The task's text checked against the stored vocabulary and macros; TaskTextInvalid."""
    parsed, problems = check_task_text(
        text, current_domain(session).vocabulary, library=stored_macros(session), **task
    )
    if problems:
        raise TaskTextInvalid(problems)
    return parsed


def _current(session: Session, task: Task) -> TaskVersion:
    return session.scalars(
        select(TaskVersion).where(
            TaskVersion.task_id == task.id, TaskVersion.version == task.current_version
        )
    ).one()


def edit_task(
    session: Session,
    name: str,
    text: str,
    version: int,
    *,
    title: str | None = None,
    seen: bool | None = None,
) -> tuple[TaskVersion, bool]:
    """A new AOG version of `name` from its text; Conflict when `version` is not the current
    one (someone saved meanwhile). Returns the current version and whether it is new (an
    unchanged graph adds none)."""
    stored = get_task(session, name)
    if version != stored.current_version:
        raise Conflict(
            f"task {name!r} is at version {stored.current_version}, not {version}: it was "
            "saved meanwhile; reload it and edit again",
            {"version": stored.current_version},
        )
    title = stored.title if title is None else title
    seen = stored.seen if seen is None else seen
    parsed = _checked(session, text, name=name, index=stored.index, title=title, seen=seen)
    t = parsed.definition
    if t.index != stored.index:
        raise TaskTextInvalid(
            [Problem("aog", t.line, 1, f"task {name} keeps its number {stored.index}")]
        )
    current = _current(session, stored)
    task_dict = {
        "index": t.index,
        "name": t.name,
        "title": t.title,
        "seen": t.seen,
        "aog": parsed.aog.to_dict(),
        "text": parsed.source,
    }
    stored.title, stored.seen = t.title, t.seen
    if current.aog_hash == _hash(task_dict["aog"]):
        if current.definition != task_dict:
            current.definition = task_dict
            _refresh_definition(session, domain_row(session))
        return current, False
    new = _add_version(session, stored, task_dict, note="edited")
    _refresh_definition(session, domain_row(session))
    return new, True


class TaskTextInvalid(ValueError):
    def __init__(self, problems: list[Problem]) -> None:
        self.problems = problems
        super().__init__("; ".join(str(p) for p in problems))


def carried_over(session: Session, task_name: str, aog: AOG) -> dict[str, int]:
    """What a new AOG does to a task's annotations: how many it still yields the plan of."""
    stored = get_task(session, task_name)
    plans = list(session.scalars(select(Annotation.plan).where(Annotation.task_id == stored.id)))
    kept = 0
    for plan in plans:
        try:
            aog.choices_for_plan(plan)
            kept += 1
        except ValueError:
            pass
    return {"annotations": len(plans), "carried_over": kept, "not_carried_over": len(plans) - kept}
