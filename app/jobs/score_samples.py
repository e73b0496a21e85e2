"""Job `score_samples`: rank the pending generated samples for the review queue.

Each pending sample gets the signals of ml.review_ranking, stored on its row so that
`GET /api/samples?rank=...` and the review page are one indexed query: its uncertainty (from
generation), `disagreement` (a committee of `committee` AOG-LSTMs trained on the same
annotations from other seeds, not registered, 0 = none; and the active Action-LSTM's plan),
`coverage` (a fact about the task's objects that no annotation of the task holds), the
combined `priority` (the default order; it also counts the or-node decisions no annotation
made in that state) and the reasons in words. generate_samples runs it after storing new
samples, the pipeline again once the new Action-LSTM is trained. Its cost is the committee's
trainings (each one AOG-LSTM training on the annotations); the rest takes about a second
for 2,600 samples.
    aogplan jobs run score_samples --wait [--param action_version=2]
"""

from __future__ import annotations

import time
from typing import Any

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select, update

from app.jobs.common import build_config, load_model, model_ref
from app.jobs.context import JobContext
from app.jobs.data import TrainingData, training_data
from app.models import GeneratedSample, Scene, Task
from app.registry import active_version
from app.storage.domain import current_domain
from app.storage.scenes import to_ml_scene
from ml.domain.aog import AtomicAction
from ml.review_ranking import Coverage, score_samples
from ml.samples import GeneratedSample as Generated

# Rows per update transaction (and per student planning call).
CHUNK = 1024


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid")

    action_version: int | None = Field(
        default=None, description="action_lstm version that disputes; default: the active one"
    )
    committee: int = Field(
        default=2, ge=0, le=16, description="AOG-LSTMs from other seeds that dispute (0: none)"
    )
    seed: int = 0
    aog_config: dict[str, Any] = Field(
        default_factory=dict, description="AOGLSTMConfig fields of the committee's members"
    )


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.planner import Planner

    started = time.perf_counter()
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        names = {t.id: t.name for t in session.scalars(select(Task))}
        data = training_data(session, domain, use_generated=False)
        rows = session.execute(
            select(GeneratedSample, Scene)
            .join(Scene, Scene.id == GeneratedSample.scene_id)
            .where(GeneratedSample.review_state == "pending")
            .order_by(GeneratedSample.id)
        ).all()
        pending = [
            (
                sample.id,
                Generated(
                    task=names[sample.task_id],
                    scene=to_ml_scene(scene, domain),
                    choices=tuple(sample.choices),
                    distributions=tuple(tuple(d) for d in sample.distributions),
                    plan=tuple(AtomicAction.parse(s) for s in sample.plan),
                    uncertainty=float(sample.uncertainty),
                ),
            )
            for sample, scene in rows
        ]
        has_student = (
            params.action_version is not None or active_version(session, "action_lstm") is not None
        )
    if not pending:
        ctx.log("no pending samples to score")
        return {"samples": 0, "student": None, "seconds": round(time.perf_counter() - started, 3)}
    coverage = Coverage.of(domain, [(a.task, a.scene, a.choices) for a in data.annotated])
    student_ref = None
    student_plans: list[Any] | None = None
    if has_student:
        row, model = load_model(
            ctx.database, ctx.settings, domain, "action_lstm", params.action_version
        )
        student_ref = model_ref(row)
        planner = Planner(domain, action_model=model)
        student_plans = []
        for start in range(0, len(pending), CHUNK):
            ctx.check_stop()
            chunk = pending[start : start + CHUNK]
            results = planner.plan_batch([(g.task, g.scene) for _, g in chunk], "constrained")
            student_plans.extend(r.plan for r in results)
    committee = []
    if params.committee and data.annotated:
        committee = train_committee(ctx, params, domain, data, [g for _, g in pending])
    ctx.log(
        f"scoring {len(pending)} pending samples against {len(data.ids['annotations'])} annotations"
        + (f" and action_lstm v{student_ref['version']}" if student_ref else " (no Action-LSTM)")
    )
    scores = score_samples(domain, [g for _, g in pending], coverage, student_plans, committee)
    for start in range(0, len(pending), CHUNK):
        ctx.check_stop()
        values = [
            {
                "id": sample_id,
                "disagreement": score.disagreement,
                "coverage": score.coverage,
                "priority": score.priority,
                "reasons": list(score.reasons),
            }
            for (sample_id, _), score in zip(
                pending[start : start + CHUNK], scores[start : start + CHUNK], strict=True
            )
        ]
        with ctx.database.transaction() as session:
            # Only rows still pending: a review made meanwhile keeps its sample as it was.
            session.execute(
                update(GeneratedSample).where(GeneratedSample.review_state == "pending"),
                values,
                execution_options={"synchronize_session": False},
            )
        ctx.progress(min(start + CHUNK, len(pending)), len(pending), stage="score_samples")
    return {
        "samples": len(pending),
        "student": student_ref,
        "disputed": sum(s.disagreement > 0 for s in scores),
        "novel": sum(s.coverage > 0 for s in scores),
        "new_decisions": sum(s.novelty > 0 for s in scores),
        "committee": len(committee),
        "seconds": round(time.perf_counter() - started, 3),
    }


def train_committee(
    ctx: JobContext, params: Params, domain: Any, data: TrainingData, samples: list[Any]
) -> list[list[tuple[int, ...]]]:
    """Each member's parse of every sample (ml.review_committee)."""
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.models.config import AOGLSTMConfig
    from ml.review_committee import committee_parses

    def on_member(k: int) -> None:
        ctx.check_stop()
        ctx.progress(k, params.committee, stage="score_samples:committee", force=True)
        if k:
            ctx.log(f"committee member {k} of {params.committee} trained")

    config = build_config(AOGLSTMConfig, params.aog_config)
    return committee_parses(
        domain, data.annotated, data.val, config, samples, params.committee, params.seed,
        on_member,
    )  # fmt: skip
