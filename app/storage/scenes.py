"""Scenes and their objects: create, update with an optimistic version check, list, convert.

A scene's objects are validated by the domain (`ml.domain.scene.Scene.from_dict`: known class,
attribute and value, one object per class, a box inside the image) and stored normalized
(omitted attributes filled with their defaults). Every write of a scene bumps `version`; an
update that names an older version is refused with a Conflict carrying the current scene, so
two people editing one scene never overwrite each other silently.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import SPLITS, Annotation, Scene, SceneObject, utcnow
from app.storage.domain import get_task
from app.storage.errors import Conflict, InvalidInput, NotFound
from ml.domain.domain import Domain
from ml.domain.scene import Scene as MLScene

SCENE_SORTS = {
    "id": Scene.id,
    "-id": Scene.id.desc(),
    "created_at": Scene.created_at,
    "-created_at": Scene.created_at.desc(),
    "updated_at": Scene.updated_at,
    "-updated_at": Scene.updated_at.desc(),
    "name": Scene.name,
}


def scene_payload(scene: Scene) -> dict[str, Any]:
    """The scene as the domain reads it (spec §2): {objects: [...], agent: {x, y}}."""
    return {
        "objects": [
            {"class": o.class_name, "bbox": [o.x, o.y, o.w, o.h], "attributes": dict(o.attributes)}
            for o in scene.objects
        ],
        "agent": {"x": scene.agent_x, "y": scene.agent_y},
    }


def to_ml_scene(scene: Scene, domain: Domain) -> MLScene:
    return MLScene.from_dict(scene_payload(scene), domain.vocabulary)


def scene_public(scene: Scene) -> dict[str, Any]:
    """Everything about a scene as JSON (what a 409 carries as the current state)."""
    return {
        "id": scene.id,
        "external_id": scene.external_id,
        "name": scene.name,
        "image": scene.image,
        "width": scene.width,
        "height": scene.height,
        "split": scene.split,
        "source": scene.source,
        "task": scene.task.name if scene.task is not None else None,
        "version": scene.version,
        "created_at": scene.created_at.isoformat() if scene.created_at else None,
        "updated_at": scene.updated_at.isoformat() if scene.updated_at else None,
        **scene_payload(scene),
    }


def validate_scene(domain: Domain, objects: Any, agent: Any = None) -> MLScene:
    """The domain's validation of a scene; its SceneError names the field and allowed values."""
    data: dict[str, Any] = {"objects": objects}
    if agent is not None:
        data["agent"] = agent
    return MLScene.from_dict(data, domain.vocabulary)


def check_split(split: str) -> str:
    if split not in SPLITS:
        raise InvalidInput(
            "split", f"unknown split {split!r}; allowed: {', '.join(SPLITS)}", list(SPLITS)
        )
    return split


def _set_objects(scene: Scene, validated: MLScene) -> None:
    scene.objects = [
        SceneObject(
            position=i,
            class_name=o.cls,
            x=o.bbox[0],
            y=o.bbox[1],
            w=o.bbox[2],
            h=o.bbox[3],
            attributes=dict(o.attributes),
        )
        for i, o in enumerate(validated.objects)
    ]
    scene.agent_x, scene.agent_y = validated.agent


def create_scene(
    session: Session,
    domain: Domain,
    *,
    objects: list[dict[str, Any]],
    agent: dict[str, float] | None = None,
    name: str = "",
    split: str = "pool",
    source: str = "upload",
    task: str | None = None,
    image: str | None = None,
    width: int | None = None,
    height: int | None = None,
    external_id: str | None = None,
) -> Scene:
    validated = validate_scene(domain, objects, agent)
    scene = Scene(
        name=name,
        split=check_split(split),
        source=source,
        task_id=get_task(session, task).id if task else None,
        image=image,
        width=width,
        height=height,
        external_id=external_id,
        version=1,
    )
    _set_objects(scene, validated)
    session.add(scene)
    session.flush()
    return scene


def get_scene(session: Session, scene_id: int, *, for_update: bool = False) -> Scene:
    query = select(Scene).where(Scene.id == scene_id)
    if for_update:
        # PostgreSQL: hold the row so that the version check and the write are one step.
        # (SQLite's BEGIN IMMEDIATE already serializes every writer.)
        query = query.with_for_update()
    scene = session.scalars(query).first()
    if scene is None:
        raise NotFound("scene", scene_id)
    return scene


_UNSET: Any = object()


def update_scene(
    session: Session,
    domain: Domain,
    scene_id: int,
    *,
    expected_version: int,
    objects: list[dict[str, Any]] | None = None,
    agent: dict[str, float] | None = None,
    name: str | None = None,
    split: str | None = None,
    task: str | None = _UNSET,
) -> Scene:
    """Change a scene; `expected_version` is the version the editor started from.

    `objects`, when given, replace all of the scene's objects. A stale version raises
    Conflict with the scene as it is now.
    """
    scene = get_scene(session, scene_id, for_update=True)
    if scene.version != expected_version:
        raise Conflict(
            f"scene {scene_id} changed since version {expected_version}: it is at version "
            f"{scene.version} (updated {scene.updated_at.isoformat()}); reload and re-apply",
            {"scene": scene_public(scene)},
        )
    if objects is not None or agent is not None:
        current = scene_payload(scene)
        validated = validate_scene(
            domain,
            objects if objects is not None else current["objects"],
            agent if agent is not None else current["agent"],
        )
        _set_objects(scene, validated)
    if name is not None:
        scene.name = name
    if split is not None:
        scene.split = check_split(split)
    if task is not _UNSET:
        scene.task_id = get_task(session, task).id if task else None
    scene.version += 1
    scene.updated_at = utcnow()
    session.flush()
    return scene


def list_scenes(
    session: Session,
    *,
    split: str | None = None,
    task: str | None = None,
    source: str | None = None,
    annotated: bool | None = None,
    sort: str = "id",
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Scene], int]:
    """Scenes matching the filters, one page of them, and how many match in all."""
    if sort not in SCENE_SORTS:
        raise InvalidInput(
            "sort", f"unknown sort {sort!r}; allowed: {', '.join(SCENE_SORTS)}", list(SCENE_SORTS)
        )
    query = select(Scene)
    if split is not None:
        query = query.where(Scene.split == check_split(split))
    if task is not None:
        query = query.where(Scene.task_id == get_task(session, task).id)
    if source is not None:
        query = query.where(Scene.source == source)
    if annotated is not None:
        has = select(Annotation.id).where(Annotation.scene_id == Scene.id).exists()
        query = query.where(has if annotated else ~has)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    page = session.scalars(query.order_by(SCENE_SORTS[sort], Scene.id).limit(limit).offset(offset))
    return list(page), total
