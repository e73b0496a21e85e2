"""Job `pipeline`: the paper's whole method in order, as one job.

1. train_aog_lstm on the annotations;
2. generate_samples on the pool with that AOG-LSTM;
3. train_action_lstm on annotated + generated plans (curriculum);
4. evaluate the new Action-LSTM and the new AOG-LSTM's parse on each split in
   `evaluate_splits` (those with data): val is what `decoder: "auto"` compares;
5. score the new pending samples for the review queue (app/jobs/score_samples.py).

The result's `loop` says what the run changed on val, before -> after (the dashboard shows
it): each kind's val sequence accuracy, the decoder `auto` serves, and the reviews it used.

Each stage's result is saved on the job as it finishes, so an attempt that re-runs the job
after a crash (its worker killed) starts at the first unfinished stage.
    aogplan jobs run pipeline --wait --param aog_config.epochs=60 --param action_config.epochs=60
"""

from __future__ import annotations

import time
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select

from app.decoder_choice import choose_decoder
from app.jobs import (
    evaluate,
    generate_samples,
    score_samples,
    train_action_lstm,
    train_aog_lstm,
)
from app.jobs.context import JobContext
from app.jobs.data import evaluation_samples
from app.models import GeneratedSample
from app.registry import active_version, get_version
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
        default_factory=lambda: ["val", "test", "test_unseen"]
    )
    activate: bool = True
    committee: int = Field(
        default=2, ge=0, le=16, description="AOG-LSTMs from other seeds that rank the review queue"
    )


def run(ctx: JobContext, params: Params) -> dict[str, Any]:
    started = time.perf_counter()
    partial = ctx.partial_result()
    stages: dict[str, Any] = dict(partial.get("stages", {}))
    if stages:
        ctx.log(f"resuming after the finished stages: {', '.join(stages)}")
    # Read before anything is trained, and kept across a resumed attempt.
    before = partial.get("before") or loop_state(ctx)

    def stage(name: str, module: Any, stage_params: dict[str, Any]) -> dict[str, Any]:
        if name in stages:
            return stages[name]
        ctx.log(f"stage {name}")
        ctx.progress(0, 1, stage=name, force=True)
        stages[name] = module.run(ctx, module.Params.model_validate(stage_params))
        ctx.save_partial_result({"stages": stages, "before": before})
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
            {"version": aog["model"]["version"], "limit": params.generate_limit, "score": False},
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
        stage(
            f"evaluate:aog_lstm:{split}",
            evaluate,
            {"kind": "aog_lstm", "version": aog["model"]["version"], "split": split},
        )
    if params.use_generated:
        stage(
            "score_samples",
            score_samples,
            {
                "action_version": action["model"]["version"],
                "committee": params.committee,
                "seed": params.seed,
                "aog_config": params.aog_config,
            },
        )
    after = loop_state(ctx, {"aog_lstm": aog["model"], "action_lstm": action["model"]})
    return {
        "models": {"aog_lstm": aog["model"], "action_lstm": action["model"]},
        "metrics": {split: stages[f"evaluate:{split}"]["metrics"] for split in splits},
        "aog_metrics": {split: stages[f"evaluate:aog_lstm:{split}"]["metrics"] for split in splits},
        "loop": {"before": before, "after": after},
        "stages": stages,
        "seconds": round(time.perf_counter() - started, 3),
    }


def loop_state(ctx: JobContext, models: dict[str, Any] | None = None) -> dict[str, Any]:
    """Val accuracy of each kind's version (the active ones, or `models`), the decoder `auto`
    serves with them, and how many reviews exist: one side of the loop's before -> after."""
    with ctx.database.transaction(readonly=True) as session:
        rows = {}
        for kind in ("action_lstm", "aog_lstm"):
            ref = (models or {}).get(kind)
            if ref is None:
                rows[kind] = active_version(session, kind)
            else:
                rows[kind] = get_version(session, kind, int(ref["version"]))
        reviews = dict(
            session.execute(
                select(GeneratedSample.review_state, func.count())
                .where(GeneratedSample.review_state != "pending")
                .group_by(GeneratedSample.review_state)
            ).all()
        )
    choice = choose_decoder(
        rows["action_lstm"].metrics if rows["action_lstm"] else None,
        rows["aog_lstm"].metrics if rows["aog_lstm"] else None,
    )
    return {
        "versions": {k: (r.version if r else None) for k, r in rows.items()},
        "val": choice.val,
        "decoder": choice.decoder,
        "reason": choice.reason,
        "reviews": {state: int(n) for state, n in reviews.items()},
    }
