"""Changes to the installed domain that a user asks for: install a folder, extend the
vocabulary, export it as a folder (a task's own changes are app.storage.task_changes). Each
is checked first and refused with a message naming the problem; the caller runs it in one
transaction, so a refused change leaves nothing stored.

Rules (docs/domains.md):
- one domain per database: a domain of another name is refused, naming both, unless the one
  held is unused (no scenes, annotations, samples or models: the household domain a first
  start installed);
- a task the database holds must stay: a folder without it is refused;
- a task keeps its number;
- the vocabulary only grows: removing an action, object, class, attribute or value that stored
  task versions, scenes or annotations use is refused, saying how many use it; so is changing
  an attribute's default (its first value) while scenes of that class are stored.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import (
    Annotation,
    GeneratedSample,
    ModelVersion,
    Scene,
    SceneObject,
    Task,
    TaskVersion,
)
from app.models import Domain as DomainRow
from app.storage.domain import (
    _hash,
    _memo,
    _refresh_definition,
    domain_row,
    install_domain,
)
from app.storage.errors import InvalidInput, NotFound
from ml.domain.aog import AOG
from ml.domain.aog_text import parse_aog_text
from ml.domain.domain import Domain
from ml.domain.validate import check_vocabulary_data
from ml.domain.vocabulary import Vocabulary


class Refused(ValueError):
    """A change the rules above refuse; the message says why and what to do."""


@dataclass
class InstallReport:
    domain: str
    added: list[str] = field(default_factory=list)
    new_versions: dict[str, int] = field(default_factory=dict)
    unchanged: list[str] = field(default_factory=list)
    vocabulary_changed: bool = False
    replaced: str | None = None

    @property
    def changed(self) -> bool:
        return bool(self.added or self.new_versions or self.vocabulary_changed or self.replaced)

    def summary(self) -> str:
        lines = [f"domain {self.domain!r}:"]
        if self.replaced:
            lines.append(f"  replaced the unused domain {self.replaced!r}")
        lines.append(f"  {len(self.added)} tasks added" + _names(self.added))
        lines.append(
            f"  {len(self.new_versions)} new AOG versions"
            + _names([f"{t} v{v}" for t, v in self.new_versions.items()])
        )
        lines.append(f"  {len(self.unchanged)} tasks unchanged")
        lines.append("  vocabulary " + ("extended" if self.vocabulary_changed else "unchanged"))
        if self.new_versions or self.vocabulary_changed:
            lines.append(
                "  models trained before no longer match the domain: run the pipeline again "
                "(annotations stay on the AOG version they were made on)"
            )
        return "\n".join(lines)

    def to_dict(self) -> dict[str, Any]:
        return {
            "domain": self.domain,
            "added": self.added,
            "new_versions": self.new_versions,
            "unchanged": self.unchanged,
            "vocabulary_changed": self.vocabulary_changed,
            "replaced": self.replaced,
        }


def _names(names: list[str]) -> str:
    return f": {', '.join(names)}" if names else ""


def _count(session: Session, query: Any) -> int:
    return session.scalar(query) or 0


def _in_use(session: Session, row: DomainRow) -> dict[str, int]:
    return {
        "scenes": _count(session, select(func.count()).select_from(Scene)),
        "annotations": _count(session, select(func.count()).select_from(Annotation)),
        "generated samples": _count(session, select(func.count()).select_from(GeneratedSample)),
        "models": _count(session, select(func.count()).select_from(ModelVersion)),
    }


def _drop_domain(session: Session, row: DomainRow) -> None:
    task_ids = list(session.scalars(select(Task.id).where(Task.domain_id == row.id)))
    session.execute(delete(TaskVersion).where(TaskVersion.task_id.in_(task_ids)))
    session.execute(delete(Task).where(Task.id.in_(task_ids)))
    session.execute(delete(DomainRow).where(DomainRow.id == row.id))
    session.flush()
    _memo(session).clear()


def install_checked(
    session: Session, domain: Domain, sources: dict[str, str] | None = None
) -> InstallReport:
    """Install `domain` under the rules of this module; Refused (nothing stored) otherwise."""
    report = InstallReport(domain.name)
    try:
        row: DomainRow | None = domain_row(session)
    except NotFound:
        row = None
    if row is not None and row.name != domain.name:
        use = _in_use(session, row)
        if any(use.values()):
            held = ", ".join(f"{n} {what}" for what, n in use.items() if n)
            raise Refused(
                f"this database holds the domain {row.name!r} ({held}); the folder is the "
                f"domain {domain.name!r}. One domain per database: give {domain.name!r} its own "
                "data directory (AOGPLAN_DATA_DIR) or database (AOGPLAN_DATABASE_URL)"
            )
        report.replaced = row.name
        _drop_domain(session, row)
        row = None
    if row is not None:
        _check_against_stored(session, row, domain)
        stored = {t.name: t for t in session.scalars(select(Task).where(Task.domain_id == row.id))}
        hashes = {
            name: (
                session.scalars(
                    select(TaskVersion).where(
                        TaskVersion.task_id == t.id, TaskVersion.version == t.current_version
                    )
                ).one()
            )
            for name, t in stored.items()
        }
        report.vocabulary_changed = row.definition["vocabulary"] != domain.vocabulary.to_dict()
        for task in domain.tasks.values():
            if task.name not in stored:
                report.added.append(task.name)
            elif hashes[task.name].aog_hash != _hash(task.aog.to_dict()):
                report.new_versions[task.name] = stored[task.name].current_version + 1
            else:
                report.unchanged.append(task.name)
    else:
        report.added = list(domain.tasks)
        report.vocabulary_changed = True
    install_domain(session, domain, sources)
    return report


def _check_against_stored(session: Session, row: DomainRow, domain: Domain) -> None:
    stored = list(
        session.scalars(select(Task).where(Task.domain_id == row.id).order_by(Task.index))
    )
    missing = [t.name for t in stored if t.name not in domain.tasks]
    if missing:
        raise Refused(
            f"the database's domain {row.name!r} has tasks the folder lacks: "
            f"{', '.join(missing)}. A task is never dropped (its annotations would lose their "
            "meaning): put it back in an .aog file (`aogplan domain export DIR` writes them all)"
        )
    renumbered = [
        f"{t.name} (number {t.index} in the database, {domain.tasks[t.name].index} in the folder)"
        for t in stored
        if domain.tasks[t.name].index != t.index
    ]
    if renumbered:
        raise Refused("a task keeps its number (models encode it): " + "; ".join(renumbered))
    taken = {t.index: t.name for t in stored}
    clashes = [
        f"{t.name} takes number {t.index} of {taken[t.index]}"
        for t in domain.tasks.values()
        if t.index in taken and taken[t.index] != t.name
    ]
    if clashes:
        raise Refused("; ".join(clashes))
    old = Vocabulary.from_dict(row.definition["vocabulary"])
    problems = vocabulary_removals(session, old, domain.vocabulary)
    if problems:
        raise Refused("the vocabulary may only grow: " + "; ".join(problems))


# -- the vocabulary ---------------------------------------------------------------------


def vocabulary_removals(session: Session, old: Vocabulary, new: Vocabulary) -> list[str]:
    """What `new` removes from `old` (or whose default it changes) that stored data uses."""
    problems: list[str] = []
    versions = list(session.scalars(select(TaskVersion)))
    annotations = list(session.execute(select(Annotation.plan)).scalars())
    samples = list(session.execute(select(GeneratedSample.plan)).scalars())

    def plan_uses(plans: list[list[str]], token: str, position: int) -> int:
        n = 0
        for plan in plans:
            for step in plan:
                action, _, obj = step.partition("(")
                if (action if position == 0 else obj.rstrip(")")) == token:
                    n += 1
                    break
        return n

    def version_uses(key: str, token: str) -> int:
        return sum(
            1 for v in versions if any(n.get(key) == token for n in v.definition["aog"]["nodes"])
        )

    for kind, key, position, old_names, new_names in (
        ("action", "action", 0, old.actions, new.actions),
        ("object", "object", 1, old.objects, new.objects),
    ):
        for name in old_names:
            if name in new_names:
                continue
            uses = {
                "task versions": version_uses(key, name),
                "annotations": plan_uses(annotations, name, position),
                "generated samples": plan_uses(samples, name, position),
            }
            if any(uses.values()):
                problems.append(f"{kind} {name!r} is used by " + _uses(uses))
    class_counts = Counter(session.execute(select(SceneObject.class_name)).scalars())
    new_classes = dict(new.classes)
    for cls, attrs in old.classes:
        if cls not in new_classes:
            if class_counts[cls]:
                problems.append(f"scene class {cls!r} is used by {class_counts[cls]} scene objects")
            continue
        new_attrs = {a.name: a for a in new_classes[cls]}
        objects = None
        for spec in attrs:
            if not class_counts[cls]:
                break
            if objects is None:
                objects = list(
                    session.scalars(
                        select(SceneObject.attributes).where(SceneObject.class_name == cls)
                    )
                )
            kept = new_attrs.get(spec.name)
            if kept is None:
                problems.append(
                    f"attribute {cls}.{spec.name} is removed while {class_counts[cls]} scene "
                    f"objects of class {cls!r} are stored"
                )
                continue
            if kept.default != spec.default:
                problems.append(
                    f"the default of {cls}.{spec.name} changes from {spec.default!r} to "
                    f"{kept.default!r} while {class_counts[cls]} scene objects of class {cls!r} "
                    "are stored (the default is the first value)"
                )
            for value in spec.values:
                if value in kept.values:
                    continue
                n = sum(1 for a in objects if (a or {}).get(spec.name) == value)
                if n:
                    problems.append(
                        f"value {cls}.{spec.name}={value!r} is used by {n} scene objects"
                    )
    return problems


def _uses(uses: dict[str, int]) -> str:
    return ", ".join(f"{n} {what}" for what, n in uses.items() if n)


def merge_vocabulary(old: dict[str, Any], change: dict[str, Any]) -> dict[str, Any]:
    """`old` with what `change` adds: new actions, objects, classes, attributes, values."""
    merged = {
        "actions": list(old["actions"]),
        "objects": list(old["objects"]),
        "classes": {
            c: {a: list(v) for a, v in (attrs or {}).items()} for c, attrs in old["classes"].items()
        },
    }
    for key in ("actions", "objects"):
        for name in change.get(key) or []:
            if name not in merged[key]:
                merged[key].append(name)
    for cls, attrs in (change.get("classes") or {}).items():
        target = merged["classes"].setdefault(cls, {})
        for attr, values in (attrs or {}).items():
            current = target.setdefault(attr, [])
            current.extend(v for v in values if v not in current)
    return merged


def replace_vocabulary(session: Session, data: Any) -> dict[str, Any]:
    """Store `data` as the vocabulary (refused if it removes what is in use); what changed."""
    problems = check_vocabulary_data(data, "vocabulary")
    if problems:
        raise InvalidInput("vocabulary", "; ".join(p.message for p in problems))
    row = domain_row(session)
    old = Vocabulary.from_dict(row.definition["vocabulary"])
    new = Vocabulary.from_dict(data)
    removed = vocabulary_removals(session, old, new)
    if removed:
        raise Refused("the vocabulary may only grow: " + "; ".join(removed))
    for task in session.scalars(select(Task).where(Task.domain_id == row.id)):
        version = session.scalars(
            select(TaskVersion).where(
                TaskVersion.task_id == task.id, TaskVersion.version == task.current_version
            )
        ).one()
        AOG.from_dict(version.definition["aog"], new, task=task.name)  # still valid?
    changed = row.definition["vocabulary"] != new.to_dict()
    row.definition = dict(row.definition, vocabulary=new.to_dict())
    _refresh_definition(session, row)
    return {"changed": changed, "vocabulary": new.to_dict(), "domain_hash": row.domain_hash}


# -- export -----------------------------------------------------------------------------


def export_files(session: Session) -> dict[str, str]:
    """File name -> text of a domain folder that installs back to exactly what is stored."""

    row = domain_row(session)
    vocabulary = dict(name=row.name, **row.definition["vocabulary"])
    files = {"vocabulary.json": json.dumps(vocabulary, indent=2, ensure_ascii=False) + "\n"}
    texts: list[tuple[int, str, str]] = []
    storage: list[dict[str, Any]] = []
    for task in session.scalars(select(Task).where(Task.domain_id == row.id).order_by(Task.index)):
        version = session.scalars(
            select(TaskVersion).where(
                TaskVersion.task_id == task.id, TaskVersion.version == task.current_version
            )
        ).one()
        definition = dict(version.definition)
        text = definition.pop("text", None)
        if text:
            texts.append((task.index, task.name, text))
        else:
            storage.append(definition)
    files.update(_aog_files(row.name, texts))
    if storage:
        files["tasks.json"] = json.dumps({"tasks": storage}, indent=1, ensure_ascii=False) + "\n"
    return files


def _aog_files(domain: str, texts: list[tuple[int, str, str]]) -> dict[str, str]:
    """One `tasks.aog` when the tasks agree on their macros, else one file per task (each with
    the macros it uses: tasks edited one by one may give one macro name two bodies)."""

    macros: dict[str, str] = {}
    statements: list[str] = []
    for _, _, text in texts:
        defs, tasks = parse_aog_text(text)
        for m in defs:
            if macros.setdefault(m.name, m.source) != m.source:
                return {f"{i:02d}_{n}.aog": t.rstrip() + "\n" for i, n, t in texts}
        statements.extend(t.source for t in tasks)
    if not texts:
        return {}
    header = f"# The tasks of the domain {domain!r}, written by `aogplan domain export`.\n\n"
    body = "\n".join(macros.values()) + ("\n\n" if macros else "") + "\n".join(statements)
    return {"tasks.aog": header + body + "\n"}
