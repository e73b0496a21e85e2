"""Background jobs: the durable queue (queue.py), workers (worker.py), one module per kind.

A kind's module defines `Params` (a pydantic model of its parameters, checked when the job is
enqueued) and `run(ctx: JobContext, params: Params) -> dict` (the result stored on the job).
Kind modules import torch and the method only inside `run`, so listing or enqueuing jobs
stays cheap.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

from pydantic import ValidationError

# kind -> module; the order is the one a user reads in help texts.
JOB_KINDS: dict[str, str] = {
    "train_aog_lstm": "app.jobs.train_aog_lstm",
    "generate_samples": "app.jobs.generate_samples",
    "train_action_lstm": "app.jobs.train_action_lstm",
    "score_samples": "app.jobs.score_samples",
    "evaluate": "app.jobs.evaluate",
    "pipeline": "app.jobs.pipeline",
}


def kind_module(kind: str) -> ModuleType:
    """The module of a job kind; ValueError naming the known kinds otherwise."""
    if kind not in JOB_KINDS:
        raise ValueError(f"unknown job kind {kind!r}; allowed: {', '.join(JOB_KINDS)}")
    return importlib.import_module(JOB_KINDS[kind])


def validate_params(kind: str, params: dict[str, Any]) -> dict[str, Any]:
    """The kind's parameters with defaults filled in, as JSON; ValueError naming a bad one."""
    module = kind_module(kind)
    if not isinstance(params, dict):
        raise ValueError(f"job {kind}: params must be an object, got {type(params).__name__}")
    try:
        checked = module.Params.model_validate(params)
    except ValidationError as exc:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in err['loc']) or 'params'}: {err['msg']}"
            + (f" (got {err['input']!r})" if "input" in err and err["type"] != "missing" else "")
            for err in exc.errors()
        )
        allowed = ", ".join(module.Params.model_fields)
        raise ValueError(f"job {kind}: {problems}. Parameters: {allowed}") from None
    return checked.model_dump(mode="json")
