"""Job `train_action_lstm`: train the Action-LSTM on annotated plus generated plans.

Annotated plans (and accepted or corrected reviews) are always in the curriculum; pending
generated samples enter as the curriculum's uncertainty threshold rises (eq. 6); rejected
samples are never used. With `config.distill` > 0 the generated samples are trained towards
the teacher's (an AOG-LSTM's) next-action distributions, mixed with their labels (ml.distill).
Registers a new `action_lstm` version and (by default) activates it.
    aogplan jobs run train_action_lstm --wait --param config.epochs=100
"""

from __future__ import annotations

import time
from typing import Any

from pydantic import Field

from app.jobs.common import TrainParams, load_model, model_ref
from app.jobs.context import JobContext
from app.jobs.data import training_data
from app.registry import save_model
from app.storage.domain import current_domain
from app.storage.errors import NotFound


class Params(TrainParams):
    use_generated: bool = Field(default=True, description="False: annotations only")
    teacher_version: int | None = Field(
        default=None,
        description="aog_lstm version whose distributions the generated samples are distilled "
        "towards (config.distill > 0); default: the active one",
    )


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.train.action_lstm import train_action_lstm

    started = time.perf_counter()
    kind, config = params.kind_and_config("action_lstm")
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        data = training_data(session, domain, use_generated=params.use_generated)
    for note in data.notes:
        ctx.log(note, level="warning")
    if not data.annotated_plans and not data.generated_plans:
        raise ValueError("no annotated or generated plans to train the Action-LSTM on")
    generated = data.generated_plans
    teacher = None
    if config.training.distill > 0 and generated:
        generated, teacher = distilled(
            ctx, domain, generated, params.teacher_version, config.training.distill
        )
    ctx.log(
        f"training the Action-LSTM on {len(data.annotated_plans)} annotated and "
        f"{len(data.generated_plans)} generated plans, validating on {len(data.val_plans)}"
    )
    result = train_action_lstm(
        domain,
        data.annotated_plans,
        generated,
        data.val_plans,
        config,
        seed=params.seed,
        callbacks=ctx.callbacks("train_action_lstm"),
        kind=kind,
    )
    ctx.check_stop()
    version = save_model(
        ctx.database,
        ctx.settings,
        kind="action_lstm",
        model=result.model,
        domain=domain,
        config={
            **config.to_dict(),
            "seed": params.seed,
            "use_generated": params.use_generated,
            "teacher": teacher,
        },
        data_ids=data.ids,
        metrics={"val": result.metrics},
        history=result.history,
        job_id=ctx.job_id,
        lease=ctx.held,
        activate=params.activate,
        step=config.training.epochs,
    )
    ctx.log(f"registered action_lstm v{version.version}" + (" (active)" if version.active else ""))
    return {
        "model": model_ref(version),
        "active": version.active,
        "metrics": {"val": result.metrics},
        "annotated": len(data.annotated_plans),
        "generated": len(data.generated_plans),
        "val_samples": len(data.val_plans),
        "teacher": teacher,
        "seconds": round(time.perf_counter() - started, 3),
    }


def distilled(
    ctx: JobContext, domain: Any, generated: list[Any], version: int | None, distill: float
) -> tuple[list[Any], dict[str, Any] | None]:
    """The generated plans with the teacher's next-action distributions (ml.distill) and
    the teacher's reference; unchanged, with a warning, when there is no AOG-LSTM to ask."""
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.distill import with_next_actions

    try:
        row, teacher = load_model(ctx.database, ctx.settings, domain, "aog_lstm", version)
    except NotFound:
        if version is not None:
            raise
        ctx.log("no active aog_lstm to distil from: training on the argmax labels", level="warning")
        return generated, None
    ctx.check_stop()
    ctx.log(f"distilling aog_lstm v{row.version}'s next-action distributions")
    return with_next_actions(teacher, domain, generated, distill), model_ref(row)
