"""Job `evaluate`: score a model version on a split with the paper's metrics.

The metrics (ml.metrics.evaluate: sequence and action accuracy, success in the simulator,
valid-parse rate, ...) are stored on the version under the split's name (with the decoder
appended when it is not the kind's default) and returned as the job's result.
    aogplan jobs run evaluate --wait --param split=test_unseen --param decoder=greedy
"""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.jobs.common import load_model, model_ref
from app.jobs.context import JobContext
from app.jobs.data import evaluation_samples
from app.registry import set_metrics
from app.schemas import Decoder, ModelKind
from app.storage.domain import current_domain
from ml.metrics import evaluate

DEFAULT_DECODER = {"action_lstm": "constrained", "aog_lstm": "aog"}


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid")

    kind: ModelKind = "action_lstm"
    version: int | None = Field(default=None, description="default: the active version")
    split: Literal["test", "test_unseen", "val", "train"] = "test"
    decoder: Decoder | None = None


def run(ctx: JobContext, params: Params) -> dict[str, Any]:

    started = time.perf_counter()
    decoder = params.decoder or DEFAULT_DECODER[params.kind]
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        samples = evaluation_samples(session, domain, params.split)
    if not samples:
        raise ValueError(f"the {params.split!r} split has no annotated scenes to evaluate on")
    row, model = load_model(ctx.database, ctx.settings, domain, params.kind, params.version)
    ctx.progress(0, 1, stage=f"evaluate:{params.split}", force=True)
    ctx.log(f"evaluating {params.kind} v{row.version} on {len(samples)} {params.split} samples")
    metrics = evaluate(model, domain, samples, decoder)
    key = params.split if decoder == DEFAULT_DECODER[params.kind] else f"{params.split}:{decoder}"
    with ctx.database.transaction() as session:
        set_metrics(session, row.id, key, metrics)
    ctx.progress(1, 1, stage=f"evaluate:{params.split}", force=True)
    return {
        "model": model_ref(row),
        "split": params.split,
        "decoder": decoder,
        "samples": len(samples),
        "metrics": metrics,
        "seconds": round(time.perf_counter() - started, 3),
    }
