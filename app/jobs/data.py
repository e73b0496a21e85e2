"""What the jobs train and evaluate on, read from the database.

- AOG-LSTM: annotations of train and pool scenes (human, imported, oracle, and corrections
  made in review), plus generated samples a reviewer accepted; reviewed ones (accepted or
  corrected) count REVIEW_WEIGHT times; validation = annotations of val scenes.
- Action-LSTM: the same annotated plans (always in the curriculum), plus pending generated
  samples with their uncertainty (admitted by the curriculum); rejected ones never.
- Evaluation: the annotations of one split.

An annotation made on an older AOG version is read with that version; its plan is carried to
the current AOG (`choices_for_plan`). Where the current AOG no longer yields that plan, the
annotation is left out and counted, never silently re-interpreted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.models import Annotation, GeneratedSample, Scene, Task, TaskVersion
from app.storage.domain import current_version
from app.storage.scenes import to_ml_scene
from ml.domain.aog import AtomicAction
from ml.domain.domain import Domain
from ml.domain.vocabulary import TASK_FAIL
from ml.samples import AnnotatedSample, PlanSample, PoolItem

TRAIN_SPLITS = ("train", "pool")
# A reviewed sample (accepted, or corrected: an annotation of source "review") counts this
# many times in both models' training sets. The review queue puts the teacher's likely
# mistakes first, so a reviewed sample is one the models got wrong or nearly so; one copy
# among ~2,600 generated ones barely moves them.
REVIEW_WEIGHT = 3


@dataclass
class TrainingData:
    annotated: list[AnnotatedSample] = field(default_factory=list)
    annotated_plans: list[PlanSample] = field(default_factory=list)
    generated_plans: list[PlanSample] = field(default_factory=list)
    val: list[AnnotatedSample] = field(default_factory=list)
    val_plans: list[PlanSample] = field(default_factory=list)
    # What the model saw, for the registry: annotation and sample ids.
    ids: dict[str, list[int]] = field(default_factory=dict)
    # Why some rows were left out (a stale AOG version), for the job log.
    notes: list[str] = field(default_factory=list)


def _choices_now(
    domain: Domain, task: Task, annotation: Annotation, current_ids: dict[int, int]
) -> tuple[int, ...] | None:
    """The annotation's choices on the task's current AOG; None if that AOG lost its plan."""
    if annotation.task_version_id == current_ids[task.id]:
        return tuple(annotation.choices)
    try:
        return tuple(domain.task(task.name).aog.choices_for_plan(annotation.plan))
    except ValueError:
        return None


def _annotations(session: Session, splits: tuple[str, ...]) -> list[tuple[Annotation, Scene]]:
    rows = session.execute(
        select(Annotation, Scene)
        .join(Scene, Scene.id == Annotation.scene_id)
        .where(Scene.split.in_(splits))
        .order_by(Annotation.id)
    ).all()
    return [(a, s) for a, s in rows]


def _current_version_ids(session: Session) -> tuple[dict[int, int], dict[int, Task]]:
    tasks = {t.id: t for t in session.scalars(select(Task))}
    return {t.id: current_version(session, t).id for t in tasks.values()}, tasks


def _plan(strings: list[str]) -> tuple[AtomicAction, ...]:
    return tuple(AtomicAction.parse(s) for s in strings)


def training_data(session: Session, domain: Domain, *, use_generated: bool = True) -> TrainingData:
    current_ids, tasks = _current_version_ids(session)
    data = TrainingData(ids={"annotations": [], "samples": [], "val_annotations": []})
    stale = 0

    def annotated(a: Annotation, scene: Scene) -> tuple[AnnotatedSample, PlanSample] | None:
        nonlocal stale
        task = tasks[a.task_id]
        choices = _choices_now(domain, task, a, current_ids)
        if choices is None:
            stale += 1
            return None
        ml_scene = to_ml_scene(scene, domain)
        sample_id = f"annotation:{a.id}"
        return (
            AnnotatedSample(task.name, ml_scene, choices, sample_id),
            PlanSample(task.name, ml_scene, _plan(a.plan), None, sample_id),
        )

    for a, scene in _annotations(session, TRAIN_SPLITS):
        pair = annotated(a, scene)
        if pair is not None:
            copies = REVIEW_WEIGHT if a.source == "review" else 1
            data.annotated.extend([pair[0]] * copies)
            data.annotated_plans.extend([pair[1]] * copies)
            data.ids["annotations"].append(a.id)
    for a, scene in _annotations(session, ("val",)):
        pair = annotated(a, scene)
        if pair is not None:
            data.val.append(pair[0])
            data.val_plans.append(pair[1])
            data.ids["val_annotations"].append(a.id)

    states = ("accepted", "pending") if use_generated else ("accepted",)
    samples = session.execute(
        select(GeneratedSample, Scene)
        .join(Scene, Scene.id == GeneratedSample.scene_id)
        .where(GeneratedSample.review_state.in_(states))
        .order_by(GeneratedSample.id)
    ).all()
    for sample, scene in samples:
        task = tasks[sample.task_id]
        if sample.task_version_id != current_ids[task.id]:
            stale += 1  # generated on an older AOG: regenerate rather than translate
            continue
        ml_scene = to_ml_scene(scene, domain)
        sample_id = f"sample:{sample.id}"
        if sample.review_state == "accepted":
            # A reviewer vouched for it: it counts as an annotation, with the review weight.
            data.annotated.extend(
                [AnnotatedSample(task.name, ml_scene, tuple(sample.choices), sample_id)]
                * REVIEW_WEIGHT
            )
            data.annotated_plans.extend(
                [PlanSample(task.name, ml_scene, _plan(sample.plan), None, sample_id)]
                * REVIEW_WEIGHT
            )
        else:
            data.generated_plans.append(
                PlanSample(task.name, ml_scene, _plan(sample.plan), sample.uncertainty, sample_id)
            )
        data.ids["samples"].append(sample.id)
    if stale:
        data.notes.append(
            f"left out {stale} annotations/samples made on an older AOG version whose plan the "
            "current AOG does not yield"
        )
    return data


def evaluation_samples(session: Session, domain: Domain, split: str) -> list[PlanSample]:
    """The annotated plans of one split (the paper's test set is `test`)."""
    data: list[PlanSample] = []
    tasks = {t.id: t for t in session.scalars(select(Task))}
    for a, scene in _annotations(session, (split,)):
        task = tasks[a.task_id]
        data.append(
            PlanSample(
                task.name, to_ml_scene(scene, domain), _plan(a.plan), None, f"annotation:{a.id}"
            )
        )
    return data


@dataclass(frozen=True)
class PoolPair:
    scene_id: int
    task_id: int
    task_version_id: int
    item: PoolItem


def required_objects(aog: Any, vocabulary: Any) -> frozenset[str]:
    """The scene classes every feasible plan of `aog` acts on (alternatives excluded)."""
    classes = set(vocabulary.class_names)
    needed: set[str] | None = None
    for plan in aog.parse_plans():
        if any(step.action == TASK_FAIL for step in plan):
            continue
        objects = {step.object for step in plan} & classes
        needed = objects if needed is None else needed & objects
    return frozenset(needed or ())


def pool_pairs(session: Session, domain: Domain, tasks: list[str] | None = None) -> list[PoolPair]:
    """(scene, task) pairs of the pool to label: a pool scene collected for a task is paired
    with it, one without with every task; a task with no annotation and no pool scene of its
    own is paired with every pool scene holding the objects all its plans need
    (`required_objects`), so a task added later is learnt from its AOG alone. Pairs someone
    annotated or reviewed are skipped."""
    all_tasks = list(session.scalars(select(Task).order_by(Task.index)))
    if tasks:
        unknown = sorted(set(tasks) - {t.name for t in all_tasks})
        if unknown:
            allowed = ", ".join(t.name for t in all_tasks)
            raise ValueError(f"unknown tasks {', '.join(unknown)}; allowed: {allowed}")
        all_tasks = [t for t in all_tasks if t.name in tasks]
    versions: dict[int, TaskVersion] = {t.id: current_version(session, t) for t in all_tasks}
    done = set(
        session.execute(
            select(Annotation.scene_id, Annotation.task_id)
            .join(Scene, Scene.id == Annotation.scene_id)
            .where(Scene.split == "pool")
        ).all()
    ) | set(
        session.execute(
            select(GeneratedSample.scene_id, GeneratedSample.task_id).where(
                GeneratedSample.review_state != "pending"
            )
        ).all()
    )
    pool = list(session.scalars(select(Scene).where(Scene.split == "pool").order_by(Scene.id)))
    # A task with neither annotations nor pool scenes of its own (one added after the data)
    # still gets pool items: every pool scene holding the objects all its plans need.
    own = {scene.task_id for scene in pool}
    annotated = set(
        session.scalars(
            select(Annotation.task_id)
            .join(Scene, Scene.id == Annotation.scene_id)
            .where(Scene.split.in_(TRAIN_SPLITS))
            .distinct()
        )
    )
    needs = {
        t.id: required_objects(domain.task(t.name).aog, domain.vocabulary)
        for t in all_tasks
        if t.id not in own and t.id not in annotated
    }
    pairs = []
    for scene in pool:
        present = {o.class_name for o in scene.objects}
        candidates = [
            t
            for t in all_tasks
            if scene.task_id in (None, t.id) or (t.id in needs and needs[t.id] <= present)
        ]
        if not candidates:
            continue
        ml_scene = to_ml_scene(scene, domain)
        for task in candidates:
            if (scene.id, task.id) in done:
                continue
            item = PoolItem(task.name, ml_scene, f"scene:{scene.id}")
            pairs.append(PoolPair(scene.id, task.id, versions[task.id].id, item))
    return pairs
