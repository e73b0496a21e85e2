"""Job `pipeline`: the paper's whole method in order, as one job.

1. train_aog_lstm on the annotations;
2. generate_samples on the pool with that AOG-LSTM;
3. train_action_lstm on annotated + generated plans (curriculum);
4. evaluate the new Action-LSTM on each split in `evaluate_splits` (those with data).

Each stage's result is saved on the job as it finishes, so an attempt that re-runs the job
after a crash (its worker killed) starts at the first unfinished stage.
    aogplan jobs run pipeline --wait --param aog_config.epochs=60 --param action_config.epochs=60
"""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.jobs import evaluate, generate_samples, train_action_lstm, train_aog_lstm
from app.jobs.context import JobContext
from app.jobs.data import evaluation_samples
from app.storage.domain import current_domain


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid")

    seed: int = 0
    aog_config: dict[str, Any] = Field(default_factory=dict, description="AOGLSTMConfig fields")
    action_config: dict[str, Any] = Field(
        default_factory=dict, description="ActionLSTMConfig fields"
    )
    use_generated: bool = True
    generate_limit: int | None = Field(default=None, ge=1)
    evaluate_splits: list[Literal["test", "test_unseen", "val", "train"]] = Field(
        default_factory=lambda: ["test", "test_unseen"]
    )
    activate: bool = True


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    started = time.perf_counter()
    stages: dict[str, Any] = dict(ctx.partial_result().get("stages", {}))
    if stages:
        ctx.log(f"resuming after the finished stages: {', '.join(stages)}")

    def stage(name: str, module: Any, stage_params: dict[str, Any]) -> dict[str, Any]:
        if name in stages:
            return stages[name]
        ctx.log(f"stage {name}")
        ctx.progress(0, 1, stage=name, force=True)
        stages[name] = module.run(ctx, module.Params.model_validate(stage_params))
        ctx.save_partial_result({"stages": stages})
        return stages[name]

    aog = stage(
        "train_aog_lstm",
        train_aog_lstm,
        {"seed": params.seed, "config": params.aog_config, "activate": params.activate},
    )
    if params.use_generated:
        stage(
            "generate_samples",
            generate_samples,
            {"version": aog["model"]["version"], "limit": params.generate_limit},
        )
    action = stage(
        "train_action_lstm",
        train_action_lstm,
        {
            "seed": params.seed,
            "config": params.action_config,
            "use_generated": params.use_generated,
            "activate": params.activate,
        },
    )
    with ctx.database.transaction(readonly=True) as session:
        domain = current_domain(session)
        splits = [s for s in params.evaluate_splits if evaluation_samples(session, domain, s)]
    for skipped in sorted(set(params.evaluate_splits) - set(splits)):
        ctx.log(f"no annotated {skipped!r} scenes: not evaluated", level="warning")
    for split in splits:
        stage(
            f"evaluate:{split}",
            evaluate,
            {"kind": "action_lstm", "version": action["model"]["version"], "split": split},
        )
    return {
        "models": {"aog_lstm": aog["model"], "action_lstm": action["model"]},
        "metrics": {split: stages[f"evaluate:{split}"]["metrics"] for split in splits},
        "stages": stages,
        "seconds": round(time.perf_counter() - started, 3),
    }
