"""Pages that show where things stand: the dashboard, jobs, models, tasks, and "Try it"."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import HTMLResponse
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.decoder_choice import choose_decoder
from app.deps import DomainDep, ReadSessionDep
from app.jobs import JOB_KINDS
from app.jobs.data import TRAIN_SPLITS
from app.models import (
    JOB_STATES,
    SPLITS,
    Annotation,
    GeneratedSample,
    Job,
    ModelVersion,
    Scene,
    Task,
)
from app.routes.pages.common import (
    ReadPage,
    annotation_count,
    counts_by,
    metric,
    model_json,
    not_found,
    scene_json,
    task_aog,
    task_by_name,
    task_json,
    tasks_of,
    vocabulary_json,
)
from app.schemas import IdQuery
from app.templating import render

router = APIRouter(include_in_schema=False)
# Below this many annotations a seen task is flagged on the dashboard (the paper: ~18 each).
FEW_ANNOTATIONS = 10


@router.get("/", response_class=HTMLResponse, dependencies=ReadPage)
def dashboard(request: Request, session: ReadSessionDep) -> HTMLResponse:
    """Per task: annotations, samples, reviews, the active models; what to do next."""
    tasks = tasks_of(session)
    # Training annotations (what the jobs learn from: train and pool scenes) apart from the
    # held-out ones (val, test), which only measure.
    annotated = _annotation_counts(session, TRAIN_SPLITS)
    held_out = _annotation_counts(session, tuple(s for s in SPLITS if s not in TRAIN_SPLITS))
    generated = counts_by(session, GeneratedSample.task_id)
    reviews: dict[int, dict[str, int]] = {}
    for task_id, state, n in session.execute(
        select(GeneratedSample.task_id, GeneratedSample.review_state, func.count()).group_by(
            GeneratedSample.task_id, GeneratedSample.review_state
        )
    ):
        reviews.setdefault(task_id, {})[state] = n
    active = list(session.scalars(select(ModelVersion).where(ModelVersion.active)))
    action_model = next((m for m in active if m.kind == "action_lstm"), None)
    aog_model = next((m for m in active if m.kind == "aog_lstm"), None)
    per_task_acc: dict[str, Any] = {}
    if action_model is not None:
        for split in ("test", "test_unseen"):
            per_task_acc.update(
                metric(action_model.metrics, split, "sequence_accuracy_per_task") or {}
            )
    rows = []
    for t in tasks:
        r = reviews.get(t.id, {})
        rows.append(
            {
                "task": t,
                "annotated": annotated.get(t.id, 0),
                "held_out": held_out.get(t.id, 0),
                "generated": generated.get(t.id, 0),
                "pending": r.get("pending", 0),
                "accepted": r.get("accepted", 0),
                "corrected": r.get("corrected", 0),
                "rejected": r.get("rejected", 0),
                "accuracy": per_task_acc.get(t.name),
            }
        )
    n_scenes = session.scalar(select(func.count()).select_from(Scene)) or 0
    running = session.scalar(
        select(func.count()).select_from(Job).where(Job.state.in_(("queued", "running")))
    )
    hints = next_steps(rows, n_scenes, aog_model, action_model, running or 0)
    loop = loop_summary(session)
    totals = {
        key: sum(r[key] for r in rows)
        for key in (
            "annotated",
            "held_out",
            "generated",
            "pending",
            "accepted",
            "corrected",
            "rejected",
        )
    }
    return render(
        request,
        "dashboard.html",
        {
            "active_nav": "dashboard",
            "rows": rows,
            "totals": totals,
            "n_scenes": n_scenes,
            "hints": hints,
            "aog_model": aog_model,
            "action_model": action_model,
            "action_test": metric(
                action_model.metrics if action_model else None, "test", "sequence_accuracy"
            ),
            "aog_test": metric(
                aog_model.metrics if aog_model else None, "test", "sequence_accuracy"
            ),
            "running_jobs": running or 0,
            "loop": loop,
        },
    )


def loop_summary(session: Session) -> dict[str, Any]:
    """The dashboard's teaching-loop card: a pipeline under way, the last one's before ->
    after on val (its result's `loop`), and the reviews made since it started."""
    pipelines = select(Job).where(Job.kind == "pipeline").order_by(Job.id.desc())
    running = session.scalars(pipelines.where(Job.state.in_(("queued", "running")))).first()
    last = session.scalars(pipelines.where(Job.state == "succeeded")).first()
    reviewed = select(func.count()).select_from(GeneratedSample)
    reviewed = reviewed.where(GeneratedSample.review_state != "pending")
    if last is not None and last.started_at is not None:
        reviewed = reviewed.where(GeneratedSample.reviewed_at >= last.started_at)
    return {
        "running": running,
        "last": (last.result or {}).get("loop") if last is not None else None,
        "reviews_since": session.scalar(reviewed) or 0,
    }


def _annotation_counts(session: Session, splits: tuple[str, ...]) -> dict[int, int]:
    query = (
        select(Annotation.task_id, func.count())
        .join(Scene, Scene.id == Annotation.scene_id)
        .where(Scene.split.in_(splits))
        .group_by(Annotation.task_id)
    )
    return {task_id: n for task_id, n in session.execute(query)}


def next_steps(
    rows: list[dict[str, Any]],
    n_scenes: int,
    aog_model: ModelVersion | None,
    action_model: ModelVersion | None,
    running: int,
) -> list[dict[str, str]]:
    """What to do next, most blocking first: each hint is {text, href, action}."""
    hints: list[dict[str, str]] = []
    if n_scenes == 0:
        hints.append(
            {
                "text": "There are no scenes yet. Upload images, or load the demo data with "
                "`aogplan seed-demo`.",
                "href": "/scenes",
                "action": "Upload scenes",
            }
        )
    few = [r for r in rows if r["task"].seen and r["annotated"] < FEW_ANNOTATIONS]
    if few and n_scenes:
        first = few[0]["task"].name
        hints.append(
            {
                "text": f"{len(few)} task{'s' if len(few) != 1 else ''} "
                f"{'have' if len(few) != 1 else 'has'} fewer than {FEW_ANNOTATIONS} "
                "annotations.",
                "href": f"/scenes?task={first}&annotated=no&split=train",
                "action": f"Annotate {first.replace('_', ' ')}",
            }
        )
    pending = sum(r["pending"] for r in rows)
    if pending:
        hints.append(
            {
                "text": f"{pending} generated sample{'s' if pending != 1 else ''} "
                "wait for review, most uncertain first.",
                "href": "/review",
                "action": "Review samples",
            }
        )
    if running:
        hints.append(
            {"text": f"{running} job(s) queued or running.", "href": "/jobs", "action": "Watch"}
        )
    elif aog_model is None or action_model is None:
        missing = "the AOG-LSTM" if aog_model is None else "the Action-LSTM"
        hints.append(
            {
                "text": f"No active model for {missing}: POST /plan answers 503 until one is "
                "trained. The pipeline trains both.",
                "href": "/jobs",
                "action": "Run the pipeline",
            }
        )
    return hints


@router.get("/jobs", response_class=HTMLResponse, dependencies=ReadPage)
def jobs_page(request: Request) -> HTMLResponse:
    """Start the pipeline or one job; watch progress, curves and logs; cancel."""

    return render(
        request,
        "jobs.html",
        {
            "active_nav": "jobs",
            "kinds": list(JOB_KINDS),
            "page_data": {"kinds": list(JOB_KINDS), "states": list(JOB_STATES)},
        },
    )


@router.get("/models", response_class=HTMLResponse, dependencies=ReadPage)
def models_page(request: Request, session: ReadSessionDep, domain: DomainDep) -> HTMLResponse:
    """Model versions per kind, their metrics (the paper's tables), activate / roll back."""
    versions = list(
        session.scalars(
            select(ModelVersion).order_by(ModelVersion.kind, ModelVersion.version.desc())
        )
    )
    by_kind: dict[str, list[ModelVersion]] = {"aog_lstm": [], "action_lstm": []}
    for m in versions:
        by_kind.setdefault(m.kind, []).append(m)
    tasks = tasks_of(session)
    active = {m.kind: m for m in versions if m.active}
    choice = choose_decoder(
        active["action_lstm"].metrics if "action_lstm" in active else None,
        active["aog_lstm"].metrics if "aog_lstm" in active else None,
    )
    return render(
        request,
        "models.html",
        {
            "active_nav": "models",
            "choice": choice,
            "by_kind": by_kind,
            "tasks": tasks,
            "metric": metric,
            "vocab": vocabulary_json(domain),
            "page_data": {"models": [model_json(m) for m in versions]},
        },
    )


@router.get("/tasks", response_class=HTMLResponse, dependencies=ReadPage)
def tasks_page(request: Request, session: ReadSessionDep, domain: DomainDep) -> HTMLResponse:
    """Every task with its AOG, or-nodes and counts."""
    tasks = tasks_of(session)
    return render(
        request,
        "tasks.html",
        {
            "active_nav": "tasks",
            "tasks": tasks,
            "annotated": counts_by(session, Annotation.task_id),
            "generated": counts_by(session, GeneratedSample.task_id),
            "or_nodes": {t.name: _or_node_count(session, t, domain) for t in tasks},
            "page_data": {"tasks": {t.name: task_json(session, t, domain) for t in tasks}},
        },
    )


def _or_node_count(session: Session, task: Task, domain: Any) -> int:
    return sum(1 for n in task_aog(session, task, domain).get("nodes", []) if n.get("type") == "or")


@router.get("/tasks/{task_name}", response_class=HTMLResponse, dependencies=ReadPage)
def task_page(
    request: Request, task_name: str, session: ReadSessionDep, domain: DomainDep
) -> HTMLResponse:
    """One task: its AOG drawn, its or-nodes in depth-first order, its data."""
    task = task_by_name(session, task_name)
    if task is None:
        return not_found(request, f"task {task_name!r}")
    data = task_json(session, task, domain)
    or_nodes = [n for n in data["aog"].get("nodes", []) if n.get("type") == "or"]
    states = counts_by(session, GeneratedSample.review_state, GeneratedSample.task_id == task.id)
    n_annotated = annotation_count(session, task)
    return render(
        request,
        "task.html",
        {
            "active_nav": "tasks",
            "task": task,
            "or_nodes": or_nodes,
            "n_annotated": n_annotated,
            "states": states,
            "n_generated": sum(states.values()),
            "page_data": {"task": data},
        },
    )


@router.get("/plan", response_class=HTMLResponse, dependencies=ReadPage)
def try_plan(
    request: Request,
    session: ReadSessionDep,
    domain: DomainDep,
    scene: Annotated[IdQuery | None, Query()] = None,
    task: Annotated[str, Query(max_length=100)] = "",
) -> HTMLResponse:
    """Try it: a scene (picked or pasted) and a task; the active model's plan, step by step."""
    tasks = tasks_of(session)
    picked = session.get(Scene, scene) if scene else None
    if picked is None:
        picked = session.scalar(select(Scene).order_by(Scene.id).limit(1))
    recent = list(session.scalars(select(Scene).order_by(Scene.id).limit(200)))
    return render(
        request,
        "plan.html",
        {
            "active_nav": "plan",
            "tasks": tasks,
            "scenes": recent,
            "picked": picked,
            "task_name": task if any(t.name == task for t in tasks) else "",
            "page_data": {
                **vocabulary_json(domain),
                "scene": scene_json(picked) if picked else None,
                "task": task,
            },
        },
    )
