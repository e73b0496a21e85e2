"""The labeling pages: the scene list with uploads, object labeling, or-node labeling."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import and_, exists, func, or_, select
from sqlalchemy.orm import Session

from app.deps import DomainDep, ModelCacheDep, ReadSessionDep
from app.model_cache import ModelCache
from app.models import (
    SPLITS,
    Annotation,
    GeneratedSample,
    ModelVersion,
    Scene,
    Task,
)
from app.routes.pages.common import (
    ReadPage,
    counts_by,
    image_url,
    not_found,
    scene_json,
    task_by_name,
    task_json,
    tasks_of,
    vocabulary_json,
)
from app.schemas import IdPath, IdQuery
from app.storage.domain import current_domain
from app.storage.scenes import to_ml_scene
from app.templating import render
from ml.samples import PoolItem

router = APIRouter(include_in_schema=False)
PAGE_SIZE = 48


@router.get("/scenes", response_class=HTMLResponse, dependencies=ReadPage)
def scenes_page(
    request: Request,
    session: ReadSessionDep,
    domain: DomainDep,
    split: Annotated[str, Query(max_length=20)] = "",
    annotated: Annotated[str, Query(max_length=5)] = "",
    task: Annotated[str, Query(max_length=100)] = "",
    page: Annotated[int, Query(ge=1, le=100_000)] = 1,
) -> HTMLResponse:
    """Scenes with thumbnails, filters (split, annotated, task) and bulk upload."""
    tasks = tasks_of(session)
    problems = []
    if split and split not in SPLITS:
        problems.append(f"unknown split {split!r}; allowed: {', '.join(SPLITS)}")
        split = ""
    if annotated not in ("", "yes", "no"):
        problems.append(f"annotated must be yes or no, got {annotated!r}")
        annotated = ""
    task_row = task_by_name(session, task) if task else None
    if task and task_row is None:
        problems.append(
            f"unknown task {task!r}; allowed: {', '.join(t.name for t in tasks) or 'none'}"
        )
        task = ""
    query = select(Scene)
    if split:
        query = query.where(Scene.split == split)
    has_annotation = exists().where(Annotation.scene_id == Scene.id)
    if task_row is not None:
        has_annotation = exists().where(
            and_(Annotation.scene_id == Scene.id, Annotation.task_id == task_row.id)
        )
        query = query.where(
            or_(Scene.task_id == task_row.id, Scene.task_id.is_(None), has_annotation)
        )
    if annotated == "yes":
        query = query.where(has_annotation)
    elif annotated == "no":
        query = query.where(~has_annotation)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    pages = max(1, -(-total // PAGE_SIZE))
    page = min(page, pages)
    scene_rows = list(
        session.scalars(query.order_by(Scene.id).offset((page - 1) * PAGE_SIZE).limit(PAGE_SIZE))
    )
    ids = [s.id for s in scene_rows]
    ann_counts = (
        counts_by(session, Annotation.scene_id, Annotation.scene_id.in_(ids)) if ids else {}
    )
    filters = {"split": split, "annotated": annotated, "task": task}
    return render(
        request,
        "scenes.html",
        {
            "active_nav": "scenes",
            "scenes": scene_rows,
            "ann_counts": ann_counts,
            "image_url": image_url,
            "tasks": tasks,
            "splits": SPLITS,
            "filters": filters,
            "problems": problems,
            "page": page,
            "pages": pages,
            "total": total,
            "page_data": {"filters": filters, "splits": list(SPLITS)},
        },
    )


def _neighbours(
    session: Session, scene_id: int, split: str | None
) -> tuple[int | None, int | None]:
    """The previous and next scene ids (in the same split when one is given)."""
    where = [Scene.split == split] if split else []
    prev_id = session.scalar(select(func.max(Scene.id)).where(Scene.id < scene_id, *where))
    next_id = session.scalar(select(func.min(Scene.id)).where(Scene.id > scene_id, *where))
    return prev_id, next_id


@router.get("/scenes/{scene_id}", response_class=HTMLResponse, dependencies=ReadPage)
def label_objects(
    request: Request,
    scene_id: IdPath,
    session: ReadSessionDep,
    domain: DomainDep,
    split: Annotated[str, Query(max_length=20)] = "",
) -> HTMLResponse:
    """Object labeling: boxes, classes, states, the agent; autosaved with a version check."""
    scene = session.get(Scene, scene_id)
    if scene is None:
        return not_found(request, f"scene {scene_id}")
    prev_id, next_id = _neighbours(session, scene_id, split if split in SPLITS else None)
    tasks = tasks_of(session)
    done = {
        task_id
        for (task_id,) in session.execute(
            select(Annotation.task_id).where(Annotation.scene_id == scene_id)
        )
    }
    return render(
        request,
        "label_objects.html",
        {
            "active_nav": "scenes",
            "scene": scene,
            "prev_id": prev_id,
            "next_id": next_id,
            "split_q": f"?split={split}" if split in SPLITS and split else "",
            "tasks": tasks,
            "done": done,
            "page_data": {"scene": scene_json(scene), **vocabulary_json(domain)},
        },
    )


@router.get(
    "/scenes/{scene_id}/tasks/{task_name}", response_class=HTMLResponse, dependencies=ReadPage
)
def label_or_nodes(
    request: Request,
    scene_id: IdPath,
    task_name: str,
    session: ReadSessionDep,
    domain: DomainDep,
    models: ModelCacheDep,
    sample: Annotated[IdQuery | None, Query()] = None,
) -> HTMLResponse:
    """Or-node labeling: the task's AOG, one branch per or-node of the parse, the plan."""
    scene = session.get(Scene, scene_id)
    if scene is None:
        return not_found(request, f"scene {scene_id}")
    task = task_by_name(session, task_name)
    if task is None:
        return not_found(request, f"task {task_name!r}")
    annotation = session.scalar(
        select(Annotation).where(Annotation.scene_id == scene_id, Annotation.task_id == task.id)
    )
    # The model's suggestion: the sample under review when correcting one, else the newest
    # generated sample for this scene and task.
    query = select(GeneratedSample).where(
        GeneratedSample.scene_id == scene_id, GeneratedSample.task_id == task.id
    )
    if sample is not None:
        query = query.where(GeneratedSample.id == sample)
    stored = session.scalar(query.order_by(GeneratedSample.id.desc()).limit(1))
    if stored is not None:
        model = (
            session.get(ModelVersion, stored.model_version_id) if stored.model_version_id else None
        )
        suggestion = {
            "sample_id": stored.id,
            "sample_version": stored.version,
            "review_state": stored.review_state,
            "choices": stored.choices,
            "distributions": stored.distributions,
            "uncertainty": stored.uncertainty,
            "model": {"kind": model.kind, "version": model.version} if model else None,
        }
    else:
        suggestion = live_suggestion(models, session, scene, task.name)
    next_id = _next_unannotated(session, task, scene)
    tasks = tasks_of(session)
    return render(
        request,
        "label_or_nodes.html",
        {
            "active_nav": "review" if sample else "scenes",
            "scene": scene,
            "task": task,
            "tasks": tasks,
            "annotation": annotation,
            "page_data": {
                "scene": scene_json(scene),
                **vocabulary_json(domain),
                "task": task_json(session, task, domain),
                "annotation": (
                    {
                        "id": annotation.id,
                        "choices": annotation.choices,
                        "version": annotation.version,
                        "plan": annotation.plan,
                        "annotator": annotation.annotator,
                        "comment": annotation.comment,
                    }
                    if annotation
                    else None
                ),
                "suggestion": suggestion,
                "correcting": sample is not None and stored is not None,
                "next_scene_id": next_id,
            },
        },
    )


def live_suggestion(
    models: ModelCache, session: Session, scene: Scene, task: str
) -> dict[str, Any] | None:
    """The active AOG-LSTM's parse of this scene for `task`, with every or-node's distribution.

    None without a loaded model, or when the scene cannot be read by the model's domain (the
    page then works without a suggestion). One forward pass: milliseconds on a CPU.
    """
    loaded = models.get("aog_lstm")
    if loaded is None:
        return None
    # Deferred: torch loads with the first suggestion, not with the pages.
    from ml.generate import generate_samples

    try:
        domain = current_domain(session)
        [generated] = generate_samples(
            loaded.model, domain, [PoolItem(task, to_ml_scene(scene, domain))]
        )
    except ValueError:
        return None
    return {
        "sample_id": None,
        "choices": list(generated.choices),
        "distributions": [list(d) for d in generated.distributions],
        "uncertainty": generated.uncertainty,
        "model": {"kind": loaded.kind, "version": loaded.version},
    }


def _next_unannotated(session: Session, task: Task, scene: Scene) -> int | None:
    """The next scene of the same split (by id, wrapping round) that this task may use and
    that has no annotation for it: annotators stay in the set they are working on."""
    lacking = ~exists().where(and_(Annotation.scene_id == Scene.id, Annotation.task_id == task.id))
    usable = or_(Scene.task_id == task.id, Scene.task_id.is_(None))
    base = select(func.min(Scene.id)).where(lacking, usable, Scene.split == scene.split)
    found = session.scalar(base.where(Scene.id > scene.id))
    if found is None:
        found = session.scalar(base.where(Scene.id < scene.id))
    return found


# The review page embeds this many samples of its queue; the next batch is a page reload.
