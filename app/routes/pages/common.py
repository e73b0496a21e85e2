"""What the page modules share: the permission every page needs, and the JSON shapes the
page scripts read (a scene, a task with its AOG, the vocabulary, a model version)."""

from __future__ import annotations

from typing import Any

from fastapi import Depends, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.deps import require
from app.models import (
    Annotation,
    ModelVersion,
    Scene,
    Task,
    TaskVersion,
)
from app.templating import render

ReadPage = [Depends(require("read"))]


def image_url(scene: Scene) -> str | None:
    """Where the browser fetches a scene's image (the scenes API serves it)."""
    return f"/api/scenes/{scene.id}/image" if scene.image else None


def scene_json(scene: Scene) -> dict[str, Any]:
    """A scene as the page scripts use it: the spec's scene plus id, version, image."""
    return {
        "id": scene.id,
        "name": scene.name or "",
        "split": scene.split,
        "source": scene.source,
        "version": scene.version,
        "width": scene.width or 640,
        "height": scene.height or 480,
        "image_url": image_url(scene),
        "task": scene.task.name if scene.task is not None else None,
        "objects": [
            {"class": o.class_name, "bbox": [o.x, o.y, o.w, o.h], "attributes": o.attributes or {}}
            for o in scene.objects
        ],
        "agent": {"x": scene.agent_x, "y": scene.agent_y},
    }


def vocabulary_json(domain: Any) -> dict[str, Any]:
    vocab = domain.vocabulary
    return {
        "classes": list(vocab.class_names),
        "class_attrs": {
            name: {spec.name: list(spec.values) for spec in attrs} for name, attrs in vocab.classes
        },
        "actions": list(vocab.actions),
        "objects": list(vocab.objects),
    }


def tasks_of(session: Session) -> list[Task]:
    return list(session.scalars(select(Task).order_by(Task.index)))


def task_aog(session: Session, task: Task, domain: Any) -> dict[str, Any]:
    """The task's current AOG in its storage form ({root, nodes}); the bundled one if absent."""
    version = session.scalar(
        select(TaskVersion).where(
            TaskVersion.task_id == task.id, TaskVersion.version == task.current_version
        )
    )
    if version is not None and isinstance(version.definition, dict):
        aog = version.definition.get("aog", version.definition)
        if isinstance(aog, dict) and "nodes" in aog:
            return aog
    try:
        return domain.task(task.name).aog.to_dict()
    except (KeyError, ValueError):
        return {"root": None, "nodes": []}


def task_json(session: Session, task: Task, domain: Any) -> dict[str, Any]:
    return {
        "name": task.name,
        "title": task.title,
        "index": task.index,
        "seen": task.seen,
        "version": task.current_version,
        "aog": task_aog(session, task, domain),
    }


def counts_by(session: Session, column: Any, *where: Any) -> dict[Any, int]:
    query = select(column, func.count()).group_by(column)
    for w in where:
        query = query.where(w)
    return {key: n for key, n in session.execute(query)}


def annotation_count(session: Session, task: Any) -> int:
    """How many annotations `task` has (on any of its AOG versions)."""
    query = select(func.count()).select_from(Annotation).where(Annotation.task_id == task.id)
    return session.scalar(query) or 0


def metric(metrics: dict | None, split: str, key: str) -> Any:
    """A metric of a model version (`metrics` is {split: {name: value}}), or None."""
    if not isinstance(metrics, dict):
        return None
    per_split = metrics.get(split)
    if isinstance(per_split, dict):
        return per_split.get(key)
    return None


def model_json(m: ModelVersion) -> dict[str, Any]:
    return {
        "id": m.id,
        "kind": m.kind,
        "version": m.version,
        "active": m.active,
        "created_at": m.created_at.isoformat() if m.created_at else None,
        "activated_at": m.activated_at.isoformat() if m.activated_at else None,
        "job_id": m.job_id,
        "metrics": m.metrics or {},
        "config": m.config or {},
        "size_bytes": m.size_bytes,
        "n_annotations": len((m.data_ids or {}).get("annotations", []) or []),
        "n_samples": len((m.data_ids or {}).get("samples", []) or []),
    }


def not_found(request: Request, what: str) -> HTMLResponse:
    return render(request, "not_found.html", {"what": what, "active_nav": None}, status_code=404)


def task_by_name(session: Session, name: str) -> Task | None:
    return session.scalar(select(Task).where(Task.name == name))
