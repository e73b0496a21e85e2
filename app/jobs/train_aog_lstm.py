"""Job `train_aog_lstm`: train the AOG-LSTM on the stored annotations and register it.

Trains on annotations of train/pool scenes plus accepted generated samples (app/jobs/data.py),
selects on val, writes a new `aog_lstm` version and (by default) activates it.
    aogplan jobs run train_aog_lstm --wait --param seed=1 --param config.epochs=50
"""

from __future__ import annotations

import time
from typing import Any

from app.jobs.common import TrainParams, model_ref
from app.jobs.context import JobContext
from app.jobs.data import training_data
from app.registry import save_model
from app.storage.domain import current_domain


class Params(TrainParams):
    """Trained on the annotations only (accepted reviews among them)."""


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    # Deferred: torch loads only in the process that runs this job, not with the job list.
    from ml.train.aog_lstm import train_aog_lstm

    started = time.perf_counter()
    kind, config = params.kind_and_config("aog_lstm")
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        data = training_data(session, domain, use_generated=False)
    for note in data.notes:
        ctx.log(note, level="warning")
    if not data.annotated:
        raise ValueError(
            "no annotations to train the AOG-LSTM on: annotate train scenes (or run "
            "`aogplan seed-demo`)"
        )
    ctx.log(
        f"training the AOG-LSTM on {len(data.annotated)} samples, validating on {len(data.val)}"
    )
    result = train_aog_lstm(
        domain,
        data.annotated,
        data.val,
        config,
        seed=params.seed,
        callbacks=ctx.callbacks("train_aog_lstm"),
        kind=kind,
    )
    ctx.check_stop()
    version = save_model(
        ctx.database,
        ctx.settings,
        kind="aog_lstm",
        model=result.model,
        domain=domain,
        config={**config.to_dict(), "seed": params.seed},
        data_ids={
            "annotations": data.ids["annotations"],
            "samples": data.ids["samples"],
            "val_annotations": data.ids["val_annotations"],
        },
        metrics={"val": result.metrics},
        history=result.history,
        job_id=ctx.job_id,
        lease=ctx.held,
        activate=params.activate,
        step=config.training.epochs,
    )
    ctx.log(f"registered aog_lstm v{version.version}" + (" (active)" if version.active else ""))
    return {
        "model": model_ref(version),
        "active": version.active,
        "metrics": {"val": result.metrics},
        "train_samples": len(data.annotated),
        "val_samples": len(data.val),
        "seconds": round(time.perf_counter() - started, 3),
    }
