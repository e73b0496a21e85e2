"""Generated samples: what the AOG-LSTM proposed for pool scenes, ranked for review, and
their review.

Rankings (ml.review_ranking, scores stored by the score_samples job): `priority` (the
default: labels the annotations do not support first), `uncertainty`, `disagreement`,
`coverage`, `random` (a fixed shuffle by id).

Review actions (the paper's human-in-the-loop step):
- `accept`: the parse is right; the sample counts as an annotation for training.
- `correct`: a reviewer gives the right choices; they become an annotation of the scene
  (source "review"), which is what training uses; the sample points at it.
- `reject`: the sample is left out of training.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Literal

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.models import REVIEW_STATES, Annotation, GeneratedSample, ModelVersion, utcnow
from app.storage.annotations import save_annotation
from app.storage.domain import get_task
from app.storage.errors import Conflict, InvalidInput, NotFound

ReviewAction = Literal["accept", "correct", "reject"]
RANKINGS = ("priority", "uncertainty", "disagreement", "coverage", "random")
DEFAULT_RANKING = "priority"
# A fixed shuffle: a multiplicative hash of the id modulo a prime (portable SQL).
_SHUFFLE_MULTIPLIER, _SHUFFLE_MODULUS = 2654435761, 4294967291


def rank_order(ranking: str) -> list[Any]:
    """ORDER BY clauses of a ranking, highest first; ties by uncertainty, then id."""
    if ranking not in RANKINGS:
        raise InvalidInput(
            "rank", f"unknown ranking {ranking!r}; allowed: {', '.join(RANKINGS)}", list(RANKINGS)
        )
    if ranking == "random":
        shuffle = (GeneratedSample.id * _SHUFFLE_MULTIPLIER) % _SHUFFLE_MODULUS
        return [shuffle, GeneratedSample.id]
    column = getattr(GeneratedSample, ranking)
    return [column.desc(), GeneratedSample.uncertainty.desc(), GeneratedSample.id]


REVIEW_ACTIONS = {"accept": "accepted", "correct": "corrected", "reject": "rejected"}


def sample_public(sample: GeneratedSample) -> dict[str, Any]:
    return {
        "id": sample.id,
        "scene_id": sample.scene_id,
        "task": sample.task.name,
        "model_version_id": sample.model_version_id,
        "job_id": sample.job_id,
        "choices": list(sample.choices),
        "distributions": [list(d) for d in sample.distributions],
        "plan": list(sample.plan),
        "feasible": sample.feasible,
        "uncertainty": sample.uncertainty,
        "scores": {
            "priority": sample.priority,
            "uncertainty": sample.uncertainty,
            "disagreement": sample.disagreement,
            "coverage": sample.coverage,
        },
        "reasons": list(sample.reasons or []),
        "review_state": sample.review_state,
        "reviewer": sample.reviewer,
        "reviewed_at": sample.reviewed_at.isoformat() if sample.reviewed_at else None,
        "annotation_id": sample.annotation_id,
        "version": sample.version,
        "created_at": sample.created_at.isoformat() if sample.created_at else None,
    }


def get_sample(session: Session, sample_id: int, *, for_update: bool = False) -> GeneratedSample:
    query = select(GeneratedSample).where(GeneratedSample.id == sample_id)
    if for_update:
        query = query.with_for_update()
    sample = session.scalars(query).first()
    if sample is None:
        raise NotFound("sample", sample_id)
    return sample


def list_samples(
    session: Session,
    *,
    task: str | None = None,
    review_state: str | None = None,
    model_version_id: int | None = None,
    rank: str = DEFAULT_RANKING,
    limit: int = 50,
    offset: int = 0,
) -> tuple[list[GeneratedSample], int]:
    """Samples in the order of `rank` (what a reviewer should look at first), and the count."""
    order = rank_order(rank)
    query = select(GeneratedSample)
    if task is not None:
        query = query.where(GeneratedSample.task_id == get_task(session, task).id)
    if review_state is not None:
        if review_state not in REVIEW_STATES:
            raise InvalidInput(
                "review_state",
                f"unknown review state {review_state!r}; allowed: {', '.join(REVIEW_STATES)}",
                list(REVIEW_STATES),
            )
        query = query.where(GeneratedSample.review_state == review_state)
    if model_version_id is not None:
        query = query.where(GeneratedSample.model_version_id == model_version_id)
    total = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    page = session.scalars(query.order_by(*order).limit(limit).offset(offset))
    return list(page), total


def review_sample(
    session: Session,
    sample_id: int,
    action: ReviewAction,
    *,
    reviewer: str = "",
    choices: Sequence[int] | None = None,
    comment: str = "",
    expected_version: int | None = None,
) -> GeneratedSample:
    """Accept, correct (with `choices`) or reject a sample.

    A sample that was reviewed already can be reviewed again only with the `expected_version`
    it was read at (two reviewers never overwrite each other silently).
    """
    if action not in REVIEW_ACTIONS:
        raise InvalidInput(
            "action",
            f"unknown review action {action!r}; allowed: accept, correct, reject",
            list(REVIEW_ACTIONS),
        )
    sample = get_sample(session, sample_id, for_update=True)
    stale = expected_version is not None and expected_version != sample.version
    if stale or (expected_version is None and sample.review_state != "pending"):
        raise Conflict(
            f"sample {sample_id} was already reviewed ({sample.review_state} by "
            f"{sample.reviewer or 'someone'}, version {sample.version}); send that version "
            "to review it again",
            {"sample": sample_public(sample)},
        )
    if action == "correct":
        if choices is None:
            raise InvalidInput("choices", "a correction needs the right or-node choices")
        existing = session.get(Annotation, sample.annotation_id) if sample.annotation_id else None
        annotation = save_annotation(
            session,
            scene_id=sample.scene_id,
            task=sample.task.name,
            choices=choices,
            annotator=reviewer,
            comment=comment,
            source="review",
            # Without a linked annotation, None: an annotation someone else made for this
            # (scene, task) is a Conflict, not something a review overwrites.
            expected_version=existing.version if existing else None,
        )
        sample.annotation_id = annotation.id
    elif choices is not None:
        raise InvalidInput("choices", f"only a correction takes choices, not {action!r}")
    elif sample.annotation_id is not None:
        # Changing a correction into accept/reject: the correction's annotation goes with it,
        # unless someone edited it since (then it is their work, and it stays).
        annotation = session.get(
            Annotation, sample.annotation_id, with_for_update=True, populate_existing=True
        )
        untouched = (
            annotation is not None
            and sample.reviewed_at is not None
            and annotation.updated_at <= sample.reviewed_at
        )
        if annotation is not None and annotation.source == "review" and untouched:
            session.delete(annotation)
        sample.annotation_id = None
    sample.review_state = REVIEW_ACTIONS[action]
    sample.reviewer = reviewer
    sample.reviewed_at = utcnow()
    sample.version += 1
    session.flush()
    return sample


def replace_pending(
    session: Session,
    rows: list[dict[str, Any]],
    *,
    job_id: int | None,
    model_version: ModelVersion | None,
) -> int:
    """Store freshly generated samples; a (scene, task)'s older *pending* sample is replaced.

    Reviewed samples stay: a reviewer's verdict is never thrown away by a re-run. Each row:
    scene_id, task_id, task_version_id, choices, distributions, plan, feasible, uncertainty.
    """
    pairs = {(r["scene_id"], r["task_id"]) for r in rows}
    scene_ids = sorted({s for s, _ in pairs})
    for start in range(0, len(scene_ids), 500):
        chunk = scene_ids[start : start + 500]
        stale = session.execute(
            select(GeneratedSample.id, GeneratedSample.scene_id, GeneratedSample.task_id).where(
                GeneratedSample.review_state == "pending", GeneratedSample.scene_id.in_(chunk)
            )
        ).all()
        ids = [i for i, s, t in stale if (s, t) in pairs]
        if ids:
            # Still pending at the delete itself: a verdict given since the select stays.
            session.execute(
                delete(GeneratedSample).where(
                    GeneratedSample.id.in_(ids), GeneratedSample.review_state == "pending"
                )
            )
    session.add_all(
        GeneratedSample(
            job_id=job_id,
            model_version_id=model_version.id if model_version else None,
            review_state="pending",
            **row,
        )
        for row in rows
    )
    session.flush()
    return len(rows)
