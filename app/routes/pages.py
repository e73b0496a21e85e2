"""The browser pages: server-rendered HTML on the same data as the JSON API.

Each page renders what it can on the server (counts, tables, lists) so it reads without
waiting for scripts; interactive pages embed their initial data as JSON (`page_data`, through
`|tojson`, which cannot close the `<script>` tag) for the modules in `static/`, which then talk
to `/api/...` and `POST /plan`. Pages only read: every change goes through the JSON API.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy import and_, exists, func, or_, select
from sqlalchemy.orm import Session

from app.deps import DomainDep, ReadSessionDep, require
from app.models import (
    JOB_STATES,
    REVIEW_STATES,
    SPLITS,
    Annotation,
    GeneratedSample,
    Job,
    ModelVersion,
    Scene,
    Task,
    TaskVersion,
)
from app.templating import STATIC_DIR, render

router = APIRouter(tags=["pages"], include_in_schema=False)
# The static files ride on this router so that including it is all an app needs.
router.mount("/static", StaticFiles(directory=str(STATIC_DIR)), name="static")

ReadPage = [Depends(require("read"))]
PAGE_SIZE = 48
# Below this many annotations a seen task is flagged on the dashboard (the paper: ~18 each).
FEW_ANNOTATIONS = 10


# --- helpers ----------------------------------------------------------------------------------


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


def _task_by_name(session: Session, name: str) -> Task | None:
    return session.scalar(select(Task).where(Task.name == name))


# --- pages ------------------------------------------------------------------------------------


@router.get("/", response_class=HTMLResponse, dependencies=ReadPage)
def dashboard(request: Request, session: ReadSessionDep) -> HTMLResponse:
    """Per task: annotations, samples, reviews, the active models; what to do next."""
    tasks = tasks_of(session)
    annotated = counts_by(session, Annotation.task_id)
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
    totals = {
        key: sum(r[key] for r in rows)
        for key in ("annotated", "generated", "pending", "accepted", "corrected", "rejected")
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
        },
    )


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
                "href": f"/scenes?task={first}&annotated=no",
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
    task_row = _task_by_name(session, task) if task else None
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
    scene_id: int,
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
    scene_id: int,
    task_name: str,
    session: ReadSessionDep,
    domain: DomainDep,
    sample: Annotated[int | None, Query(ge=1)] = None,
) -> HTMLResponse:
    """Or-node labeling: the task's AOG, one branch per or-node of the parse, the plan."""
    scene = session.get(Scene, scene_id)
    if scene is None:
        return not_found(request, f"scene {scene_id}")
    task = _task_by_name(session, task_name)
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
        suggestion = live_suggestion(request, session, scene, task.name)
    next_id = _next_unannotated(session, task, scene_id)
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
    request: Request, session: Session, scene: Scene, task: str
) -> dict[str, Any] | None:
    """The active AOG-LSTM's parse of this scene for `task`, with every or-node's distribution.

    None without a loaded model, or when the scene cannot be read by the model's domain (the
    page then works without a suggestion). One forward pass: milliseconds on a CPU.
    """
    cache = getattr(request.app.state, "models", None)
    loaded = cache.get("aog_lstm") if cache is not None else None
    if loaded is None:
        return None
    from app.storage.domain import current_domain
    from app.storage.scenes import to_ml_scene
    from ml.generate import generate_samples
    from ml.samples import PoolItem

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


def _next_unannotated(session: Session, task: Task, after: int) -> int | None:
    """The next scene (by id, wrapping round) that this task may use and has no annotation."""
    lacking = ~exists().where(and_(Annotation.scene_id == Scene.id, Annotation.task_id == task.id))
    usable = or_(Scene.task_id == task.id, Scene.task_id.is_(None))
    base = select(func.min(Scene.id)).where(lacking, usable, Scene.split != "pool")
    found = session.scalar(base.where(Scene.id > after))
    if found is None:
        found = session.scalar(base.where(Scene.id < after))
    return found


# The review page embeds this many samples of its queue; the next batch is a page reload.
REVIEW_BATCH = 60


@router.get("/review", response_class=HTMLResponse, dependencies=ReadPage)
def review_page(
    request: Request,
    session: ReadSessionDep,
    domain: DomainDep,
    task: Annotated[str, Query(max_length=100)] = "",
    state: Annotated[str, Query(max_length=20)] = "pending",
    min_uncertainty: Annotated[float | None, Query(ge=0, le=100, allow_inf_nan=False)] = None,
    max_uncertainty: Annotated[float | None, Query(ge=0, le=100, allow_inf_nan=False)] = None,
) -> HTMLResponse:
    """Generated samples, most uncertain first: accept, correct or reject each."""
    tasks = tasks_of(session)
    problems = []
    if state not in REVIEW_STATES:
        problems.append(f"unknown review state {state!r}; allowed: {', '.join(REVIEW_STATES)}")
        state = "pending"
    task_row = _task_by_name(session, task) if task else None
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
            select(GeneratedSample)
            .where(*where)
            .order_by(GeneratedSample.uncertainty.desc(), GeneratedSample.id)
            .limit(REVIEW_BATCH)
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
    }
    used_tasks = {q["task"] for q in queue}
    return render(
        request,
        "review.html",
        {
            "active_nav": "review",
            "tasks": tasks,
            "states": REVIEW_STATES,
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


@router.get("/jobs", response_class=HTMLResponse, dependencies=ReadPage)
def jobs_page(request: Request) -> HTMLResponse:
    """Start the pipeline or one job; watch progress, curves and logs; cancel."""
    from app.jobs import JOB_KINDS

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
    return render(
        request,
        "models.html",
        {
            "active_nav": "models",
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
    task = _task_by_name(session, task_name)
    if task is None:
        return not_found(request, f"task {task_name!r}")
    data = task_json(session, task, domain)
    or_nodes = [n for n in data["aog"].get("nodes", []) if n.get("type") == "or"]
    states = counts_by(session, GeneratedSample.review_state, GeneratedSample.task_id == task.id)
    n_annotated = session.scalar(
        select(func.count()).select_from(Annotation).where(Annotation.task_id == task.id)
    )
    return render(
        request,
        "task.html",
        {
            "active_nav": "tasks",
            "task": task,
            "or_nodes": or_nodes,
            "n_annotated": n_annotated or 0,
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
    scene: Annotated[int | None, Query(ge=1)] = None,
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
