"""The review page: generated samples in the queue's order (priority by default, or another
ranking), each with the reasons it is there, to accept, correct or reject."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import func, select

from app.deps import DomainDep, ReadSessionDep
from app.models import (
    REVIEW_STATES,
    GeneratedSample,
    ModelVersion,
    Scene,
)
from app.routes.pages.common import (
    ReadPage,
    counts_by,
    scene_json,
    task_by_name,
    task_json,
    tasks_of,
    vocabulary_json,
)
from app.storage.samples import DEFAULT_RANKING, RANKINGS, rank_order
from app.templating import render

router = APIRouter(include_in_schema=False)
REVIEW_BATCH = 60
RANKING_LABELS = (
    ("priority", "priority: unsupported by the annotations first"),
    ("uncertainty", "most uncertain first"),
    ("disagreement", "other models disagree"),
    ("coverage", "unlike every annotation"),
    ("random", "random"),
)


@router.get("/review", response_class=HTMLResponse, dependencies=ReadPage)
def review_page(
    request: Request,
    session: ReadSessionDep,
    domain: DomainDep,
    task: Annotated[str, Query(max_length=100)] = "",
    state: Annotated[str, Query(max_length=20)] = "pending",
    min_uncertainty: Annotated[float | None, Query(ge=0, le=100, allow_inf_nan=False)] = None,
    max_uncertainty: Annotated[float | None, Query(ge=0, le=100, allow_inf_nan=False)] = None,
    rank: Annotated[str, Query(max_length=20)] = DEFAULT_RANKING,
) -> HTMLResponse:
    """Generated samples in the queue's order: accept, correct or reject each."""
    tasks = tasks_of(session)
    problems = []
    if rank not in RANKINGS:
        problems.append(f"unknown order {rank!r}; allowed: {', '.join(RANKINGS)}")
        rank = DEFAULT_RANKING
    if state not in REVIEW_STATES:
        problems.append(f"unknown review state {state!r}; allowed: {', '.join(REVIEW_STATES)}")
        state = "pending"
    task_row = task_by_name(session, task) if task else None
    if task and task_row is None:
        problems.append(
            f"unknown task {task!r}; allowed: {', '.join(t.name for t in tasks) or 'none'}"
        )
        task = ""
    if (
        min_uncertainty is not None
        and max_uncertainty is not None
        and min_uncertainty > max_uncertainty
    ):
        problems.append(
            f"uncertainty from {min_uncertainty} is above to {max_uncertainty}; both ignored"
        )
        min_uncertainty = max_uncertainty = None
    # The uncertainty range filters here: the samples API filters by task and state only.
    where = [GeneratedSample.review_state == state]
    if task_row is not None:
        where.append(GeneratedSample.task_id == task_row.id)
    if min_uncertainty is not None:
        where.append(GeneratedSample.uncertainty >= min_uncertainty)
    if max_uncertainty is not None:
        where.append(GeneratedSample.uncertainty <= max_uncertainty)
    matching = session.scalar(select(func.count()).select_from(GeneratedSample).where(*where))
    batch = list(
        session.scalars(
            select(GeneratedSample).where(*where).order_by(*rank_order(rank)).limit(REVIEW_BATCH)
        )
    )
    models = {
        m.id: {"kind": m.kind, "version": m.version}
        for m in session.scalars(
            select(ModelVersion).where(
                ModelVersion.id.in_({s.model_version_id for s in batch if s.model_version_id})
            )
        )
    }
    scene_ids = {s.scene_id for s in batch}
    scenes = {
        sc.id: scene_json(sc)
        for sc in session.scalars(select(Scene).where(Scene.id.in_(scene_ids)))
    }
    names = {t.id: t.name for t in tasks}
    queue = [
        {
            "id": s.id,
            "scene_id": s.scene_id,
            "task": names.get(s.task_id, ""),
            "choices": s.choices,
            "distributions": s.distributions,
            "plan": s.plan,
            "feasible": s.feasible,
            "uncertainty": s.uncertainty,
            "reasons": list(s.reasons or []),
            "review_state": s.review_state,
            "reviewer": s.reviewer,
            "version": s.version,
            "model": models.get(s.model_version_id),
        }
        for s in batch
    ]
    counts = counts_by(session, GeneratedSample.review_state)
    filters = {
        "task": task,
        "state": state,
        "min_uncertainty": min_uncertainty,
        "max_uncertainty": max_uncertainty,
        "rank": rank,
    }
    used_tasks = {q["task"] for q in queue}
    return render(
        request,
        "review.html",
        {
            "active_nav": "review",
            "tasks": tasks,
            "states": REVIEW_STATES,
            "rankings": RANKING_LABELS,
            "counts": counts,
            "problems": problems,
            "filters": filters,
            "matching": matching or 0,
            "page_data": {
                **vocabulary_json(domain),
                "filters": filters,
                "queue": queue,
                "matching": matching or 0,
                "scenes": scenes,
                "tasks": {
                    t.name: task_json(session, t, domain) for t in tasks if t.name in used_tasks
                },
                "counts": {s: counts.get(s, 0) for s in REVIEW_STATES},
            },
        },
    )
