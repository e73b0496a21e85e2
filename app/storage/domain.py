"""The domain in the database: tasks and their versioned AOGs, and the ml Domain built from them.

The service works with one domain (the household one unless another is installed). Each task
has numbered AOG versions; `tasks.current_version` is the one new annotations use. Editing an
AOG adds a version, so an annotation keeps meaning what it meant: its choices are read with the
AOG version it was made on (`aog_for_version`), never silently with a newer one.
"""

from __future__ import annotations

import hashlib
import json
import threading
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Domain as DomainRow
from app.models import Task, TaskVersion
from app.storage.errors import InvalidInput, NotFound
from ml.domain.aog import AOG
from ml.domain.domain import Domain
from ml.domain.vocabulary import Vocabulary

# Parsed domains/AOGs keyed by content hash: rows never change under a hash, so the cache
# never goes stale, and a bulk import does not re-parse the same graph 4,000 times.
_domains: dict[str, Domain] = {}
_aogs: dict[tuple[str, str], AOG] = {}
_cache_lock = threading.Lock()


def _memo(session: Session) -> dict[Any, Any]:
    """Rows looked up in this session (tasks, versions, the domain row): an import of thousands
    of rows asks for the same dozen many times. Cleared whenever this module changes them."""
    return session.info.setdefault("aogplan_domain_memo", {})


def _hash(data: Any) -> str:
    return hashlib.sha256(
        json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()


def install_domain(
    session: Session, domain: Domain, sources: dict[str, str] | None = None
) -> DomainRow:
    """Store `domain` (idempotent): new tasks are added, a changed AOG becomes a new version.

    `sources` maps a task to its text in the AOG notation (its macros, then its statement),
    kept on the version so that `aogplan domain export` writes back what was installed.
    The checks that refuse an install (another domain, a missing task, a vocabulary entry in
    use removed) are app.storage.domain_changes.install_checked's; this stores."""
    _memo(session).clear()
    sources = sources or {}
    row = session.scalars(select(DomainRow).where(DomainRow.name == domain.name)).first()
    vocabulary = domain.vocabulary.to_dict()
    if row is None:
        row = DomainRow(name=domain.name, definition={"vocabulary": vocabulary}, domain_hash="")
        session.add(row)
        session.flush()
    else:
        row.definition = dict(row.definition, vocabulary=vocabulary)
    existing = {t.name: t for t in session.scalars(select(Task).where(Task.domain_id == row.id))}
    for task_dict in domain.to_dict()["tasks"]:
        if task_dict["name"] in sources:
            task_dict["text"] = sources[task_dict["name"]]
        task = existing.get(task_dict["name"])
        if task is None:
            task = Task(
                domain_id=row.id,
                index=task_dict["index"],
                name=task_dict["name"],
                title=task_dict["title"],
                seen=task_dict["seen"],
                current_version=0,
            )
            session.add(task)
            session.flush()
        current = _current_version_row(session, task) if task.current_version else None
        if current is None or current.aog_hash != _hash(task_dict["aog"]):
            _add_version(session, task, task_dict, note="installed from the domain files")
        else:
            # The same graph with another title, seen flag or layout of its text: the version
            # stays (annotations keep it); what it says about the task follows the files.
            updated = dict(current.definition, title=task_dict["title"], seen=task_dict["seen"])
            if "text" in task_dict:
                updated["text"] = task_dict["text"]
            if updated != current.definition:
                current.definition = updated
        task.title, task.seen = task_dict["title"], task_dict["seen"]
    _refresh_definition(session, row)
    return row


def _add_version(session: Session, task: Task, task_dict: dict, *, note: str) -> TaskVersion:
    number = (
        session.scalar(
            select(TaskVersion.version)
            .where(TaskVersion.task_id == task.id)
            .order_by(TaskVersion.version.desc())
            .limit(1)
        )
        or 0
    ) + 1
    version = TaskVersion(
        task_id=task.id,
        version=number,
        definition=task_dict,
        aog_hash=_hash(task_dict["aog"]),
        note=note,
    )
    session.add(version)
    task.current_version = number
    session.flush()
    return version


def _refresh_definition(session: Session, row: DomainRow) -> None:
    """Rebuild the stored domain (vocabulary + every task's current AOG) and its hash."""
    _memo(session).clear()
    tasks = [
        _current_version_row(session, task).definition
        for task in session.scalars(
            select(Task).where(Task.domain_id == row.id).order_by(Task.index)
        )
    ]
    definition = {"name": row.name, "vocabulary": row.definition["vocabulary"], "tasks": tasks}
    built = Domain.from_dict(definition)
    row.definition = definition
    row.domain_hash = built.hash()
    session.flush()


def _current_version_row(session: Session, task: Task) -> TaskVersion:
    key = ("version", task.id, task.current_version)
    if key in _memo(session):
        return _memo(session)[key]
    version = session.scalars(
        select(TaskVersion).where(
            TaskVersion.task_id == task.id, TaskVersion.version == task.current_version
        )
    ).first()
    if version is None:
        raise NotFound("task version", f"{task.name} v{task.current_version}")
    _memo(session)[key] = version
    return version


def domain_row(session: Session) -> DomainRow:
    """The service's domain row; NotFound until `aogplan seed-demo` (or an install) ran."""
    memo = _memo(session)
    if "domain" in memo:
        return memo["domain"]
    row = session.scalars(select(DomainRow).order_by(DomainRow.id).limit(1)).first()
    if row is None:
        raise NotFound(
            "domain",
            "installed: run `aogplan domain install DIR` (or `aogplan seed-demo` for the demo)",
        )
    memo["domain"] = row
    return row


def current_domain(session: Session) -> Domain:
    """The ml Domain of the stored tasks at their current AOG versions (cached by hash)."""
    row = domain_row(session)
    with _cache_lock:
        domain = _domains.get(row.domain_hash)
    if domain is None:
        domain = Domain.from_dict(row.definition, file=f"database domain {row.name!r}")
        with _cache_lock:
            _domains[row.domain_hash] = domain
    return domain


def get_task(session: Session, name: str) -> Task:
    """A task by name; InvalidInput naming the known tasks otherwise."""
    memo = _memo(session)
    if ("task", name) in memo:
        return memo[("task", name)]
    task = session.scalars(select(Task).where(Task.name == name)).first()
    if task is not None:
        memo[("task", name)] = task
    if task is None:
        names = list(session.scalars(select(Task.name).order_by(Task.index)))
        raise InvalidInput("task", f"unknown task {name!r}; allowed: {', '.join(names)}", names)
    return task


def list_tasks(session: Session) -> list[Task]:
    return list(session.scalars(select(Task).order_by(Task.index)))


def current_version(session: Session, task: Task) -> TaskVersion:
    return _current_version_row(session, task)


def aog_for_version(session: Session, version: TaskVersion) -> AOG:
    """The AOG of one task version, as annotations made on it read their choices."""
    key = (version.aog_hash, domain_row(session).domain_hash)
    with _cache_lock:
        aog = _aogs.get(key)
    if aog is None:
        vocabulary = current_domain(session).vocabulary
        aog = AOG.from_dict(version.definition["aog"], vocabulary, task=version.definition["name"])
        with _cache_lock:
            _aogs[key] = aog
    return aog


def add_task_version(
    session: Session, task_name: str, aog: dict[str, Any], *, note: str = ""
) -> TaskVersion:
    """Edit a task's AOG: validate it and store it as the task's new current version.

    Existing annotations stay on their version. Models trained on the old domain no longer
    match its hash and stop loading, so the AOG-LSTM and Action-LSTM must be retrained.
    """
    task = get_task(session, task_name)
    vocabulary: Vocabulary = current_domain(session).vocabulary
    AOG.from_dict(aog, vocabulary, task=task.name, file="edited AOG")  # DomainError if invalid
    current = _current_version_row(session, task)
    if current.aog_hash == _hash(aog):
        return current
    task_dict = dict(current.definition, aog=aog)
    version = _add_version(session, task, task_dict, note=note or "edited")
    _refresh_definition(session, domain_row(session))
    return version
