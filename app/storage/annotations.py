"""Annotations: the or-node choices a person made for a (scene, task), and the plan they yield.

Choices are validated against the task's current AOG version and the annotation remembers
that version; the plan is computed with `AOG.plan`. One annotation per (scene, task): saving
again updates it, with the same optimistic version check as scenes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.models import Annotation, Scene, utcnow
from app.storage.domain import aog_for_version, current_version, get_task
from app.storage.errors import Conflict, InvalidInput, NotFound
from app.storage.scenes import check_split, get_scene
from ml.domain.aog import AOG, TASK_FAIL_ACTION, plan_strings


def annotation_public(annotation: Annotation) -> dict[str, Any]:
    return {
        "id": annotation.id,
        "scene_id": annotation.scene_id,
        "task": annotation.task.name,
        "task_version": annotation.task_version.version,
        "choices": list(annotation.choices),
        "plan": list(annotation.plan),
        "feasible": annotation.feasible,
        "annotator": annotation.annotator,
        "comment": annotation.comment,
        "source": annotation.source,
        "version": annotation.version,
        "created_at": annotation.created_at.isoformat() if annotation.created_at else None,
        "updated_at": annotation.updated_at.isoformat() if annotation.updated_at else None,
    }


def plan_of(aog: AOG, choices: Sequence[int]) -> tuple[list[str], bool]:
    """The plan (as strings) and feasibility of complete choices; ChoiceError if incomplete."""
    if not isinstance(choices, list | tuple) or not all(
        isinstance(c, int) and not isinstance(c, bool) for c in choices
    ):
        raise InvalidInput(
            "choices", f"must be a list of branch indices (integers), got {choices!r}"
        )
    plan = aog.plan(list(choices))
    return plan_strings(plan), plan != [TASK_FAIL_ACTION]


def choices_of_plan(aog: AOG, plan: Sequence[str]) -> list[int]:
    """The choices whose parse yields `plan`; PlanError naming the first step off the grammar."""
    return aog.choices_for_plan(list(plan))


def get_annotation(session: Session, annotation_id: int, *, for_update: bool = False) -> Annotation:
    query = select(Annotation).where(Annotation.id == annotation_id)
    if for_update:
        query = query.with_for_update()
    annotation = session.scalars(query).first()
    if annotation is None:
        raise NotFound("annotation", annotation_id)
    return annotation


def find_annotation(session: Session, scene_id: int, task_id: int) -> Annotation | None:
    return session.scalars(
        select(Annotation)
        .where(Annotation.scene_id == scene_id, Annotation.task_id == task_id)
        .with_for_update()
    ).first()


def save_annotation(
    session: Session,
    *,
    scene_id: int,
    task: str,
    choices: Sequence[int] | None = None,
    plan: Sequence[str] | None = None,
    annotator: str = "",
    comment: str = "",
    source: str = "human",
    expected_version: int | None = None,
) -> Annotation:
    """Create or update the annotation of (scene, task).

    Give `choices` (what the labeling UI sends) or a `plan` (its choices are recovered; a
    plan that no parse yields is a PlanError). Updating an existing annotation needs the
    `expected_version` it was read at; without it, or with a stale one, a Conflict carries
    the annotation as it is now.
    """
    scene = get_scene(session, scene_id)
    task_row = get_task(session, task)
    version = current_version(session, task_row)
    aog = aog_for_version(session, version)
    if choices is None and plan is None:
        raise InvalidInput("choices", "give the or-node choices (or the plan they yield)")
    if choices is None:
        choices = choices_of_plan(aog, plan or [])
    plan_list, feasible = plan_of(aog, choices)
    if plan is not None and list(plan) != plan_list:
        raise InvalidInput(
            "plan",
            f"the choices {list(choices)} yield {plan_list}, not the plan given {list(plan)}",
        )
    annotation = find_annotation(session, scene.id, task_row.id)
    if annotation is None:
        if expected_version not in (None, 0):
            raise Conflict(
                f"scene {scene.id} has no {task} annotation (it may have been deleted); "
                "save without a version to create it",
                {"annotation": None},
            )
        annotation = Annotation(scene_id=scene.id, task_id=task_row.id, version=0)
        session.add(annotation)
    elif expected_version != annotation.version:
        said = "no version" if expected_version is None else f"version {expected_version}"
        raise Conflict(
            f"the {task} annotation of scene {scene.id} is at version {annotation.version} "
            f"(by {annotation.annotator or 'someone'}, {annotation.updated_at.isoformat()}); "
            f"this save was based on {said}: reload and re-apply",
            {"annotation": annotation_public(annotation)},
        )
    annotation.task_version_id = version.id
    annotation.choices = [int(c) for c in choices]
    annotation.plan = plan_list
    annotation.feasible = feasible
    annotation.annotator = annotator
    annotation.comment = comment
    annotation.source = source
    annotation.version += 1
    annotation.updated_at = utcnow()
    session.flush()
    session.refresh(annotation)
    return annotation


def list_annotations(
    session: Session,
    *,
    task: str | None = None,
    scene_id: int | None = None,
    split: str | None = None,
    annotator: str | None = None,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[Annotation], int]:
    query = select(Annotation)
    if task is not None:
        query = query.where(Annotation.task_id == get_task(session, task).id)
    if scene_id is not None:
        query = query.where(Annotation.scene_id == scene_id)
    if split is not None:
        query = query.join(Scene, Scene.id == Annotation.scene_id).where(
            Scene.split == check_split(split)
        )
    if annotator is not None:
        query = query.where(Annotation.annotator == annotator)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    page = session.scalars(query.order_by(Annotation.id).limit(limit).offset(offset))
    return list(page), total
