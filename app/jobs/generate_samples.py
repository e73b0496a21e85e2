"""Job `generate_samples`: the AOG-LSTM labels the pool; samples are stored for review.

Every (scene, task) pair of the pool (app/jobs/data.py: pool_pairs) gets the model's greedy
parse, every or-node's distribution and the uncertainty (mean entropy); a pair's older
*pending* sample is replaced, reviewed ones are kept. Then the pending samples are ranked
for review (app/jobs/score_samples.py) unless `score=false` (the pipeline ranks them once its
Action-LSTM is trained, with its committee of AOG-LSTMs).
    aogplan jobs run generate_samples --wait [--param version=3] [--param tasks='["make_tea"]']
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from app.jobs import score_samples
from app.jobs.common import load_model, model_ref
from app.jobs.context import JobContext
from app.jobs.data import pool_pairs
from app.storage.domain import current_domain
from app.storage.samples import replace_pending
from ml.domain.aog import TASK_FAIL_ACTION, plan_strings

# Pairs per chunk: one generation call, one stored transaction, one cancellation check.
CHUNK = 2048


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid")

    version: int | None = Field(default=None, description="aog_lstm version; default: active")
    tasks: list[str] | None = Field(default=None, description="only these tasks")
    batch_size: int = Field(default=512, ge=1, le=8192)
    limit: int | None = Field(default=None, ge=1, description="at most this many pairs")
    score: bool = Field(
        default=True, description="rank the pending samples for review (score_samples) after"
    )


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.generate import generate_samples

    started = time.perf_counter()
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        pairs = pool_pairs(session, domain, params.tasks)
    if params.limit is not None:
        pairs = pairs[: params.limit]
    if not pairs:
        raise ValueError("the pool is empty: add scenes with split 'pool' (or seed the demo)")
    row, model = load_model(ctx.database, ctx.settings, domain, "aog_lstm", params.version)
    ctx.log(f"labeling {len(pairs)} pool pairs with aog_lstm v{row.version}")
    by_task: Counter[str] = Counter()
    uncertainty_sum = 0.0
    infeasible = 0
    for start in range(0, len(pairs), CHUNK):
        ctx.check_stop()
        chunk = pairs[start : start + CHUNK]
        generated = generate_samples(model, domain, [p.item for p in chunk], params.batch_size)
        by_id = {p.item.sample_id + "|" + p.item.task: p for p in chunk}
        rows = []
        for sample in generated:
            pair = by_id[sample.sample_id + "|" + sample.task]
            feasible = list(sample.plan) != [TASK_FAIL_ACTION]
            rows.append(
                dict(
                    scene_id=pair.scene_id,
                    task_id=pair.task_id,
                    task_version_id=pair.task_version_id,
                    choices=list(sample.choices),
                    distributions=[list(d) for d in sample.distributions],
                    plan=plan_strings(sample.plan),
                    feasible=feasible,
                    uncertainty=float(sample.uncertainty),
                )
            )
            by_task[sample.task] += 1
            uncertainty_sum += float(sample.uncertainty)
            infeasible += not feasible
        with ctx.database.transaction() as session:
            replace_pending(session, rows, job_id=ctx.job_id, model_version=row)
        done = start + len(chunk)
        ctx.progress(done, len(pairs), stage="generate_samples", force=True)
    seconds = time.perf_counter() - started
    n = sum(by_task.values())
    ctx.log(f"stored {n} samples in {seconds:.1f}s")
    scored = score_samples.run(ctx, score_samples.Params(committee=0)) if params.score else None
    return {
        "scored": scored,
        "model": model_ref(row),
        "samples": n,
        "by_task": dict(by_task),
        "infeasible": infeasible,
        "mean_uncertainty": uncertainty_sum / n if n else None,
        "seconds": round(seconds, 3),
    }
