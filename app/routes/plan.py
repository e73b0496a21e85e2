"""POST /plan and POST /plan/batch: a plan for a task in a scene, from the active model.

The contract is docs/api.md's: the request names a task and a scene (spec §2), the
response the plan with each step's probability, whether it is a valid parse of the task's AOG,
the decoder and the model version that answered. Concurrent requests share forward passes
(app.batching); /plan/batch runs its items in full batches and reports per-item errors.
POST /plan/validate checks a /plan body without planning (and without a model).
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter, Depends
from pydantic import BaseModel, ValidationError

from app.deps import PlannerDep, SettingsDep, require_scope
from app.errors import ApiError, invalid, summarize, validation_fields
from app.planning import NoActiveModel, PlanItem
from app.schemas import (
    ErrorResponse,
    PlanBatchRequest,
    PlanBatchResponse,
    PlanRequest,
    PlanResponse,
)

router = APIRouter(tags=["plan"], dependencies=[Depends(require_scope("plan"))])

ERRORS: dict[int | str, dict[str, Any]] = {
    422: {
        "model": ErrorResponse,
        "description": "Invalid request: the body names the field and the allowed values "
        "(unknown task, class, attribute or value; a duplicate class; a bbox outside the image).",
    },
    503: {"model": ErrorResponse, "description": "No active model: the body names the job to run."},
}


@router.post("/plan", response_model=PlanResponse, responses=ERRORS)
async def plan(body: PlanRequest, planner: PlannerDep) -> dict[str, Any]:
    """Plan one task in one scene with the active model."""
    item = planner.validate(body)
    decoder = planner.resolve(body.decoder)
    planner.require_model(decoder)  # 503 naming the job to run
    return await planner.plan(decoder, item)


class PlanValidResponse(BaseModel):
    valid: Literal[True] = True


@router.post(
    "/plan/validate",
    response_model=PlanValidResponse,
    responses={422: ERRORS[422]},
)
async def plan_validate(body: PlanRequest, planner: PlannerDep) -> dict[str, bool]:
    """Check a POST /plan body (task, scene, decoder) without planning: `{"valid": true}` or
    the 422 /plan would give. Needs no active model."""
    # A robot can check what its detector produced before it asks for a plan; the serving
    # benchmark uses it as the HTTP floor: the same body, the same auth and validation, no
    # model.
    planner.validate(body)
    return {"valid": True}


@router.post("/plan/batch", response_model=PlanBatchResponse, responses=ERRORS)
async def plan_batch(
    body: PlanBatchRequest, planner: PlannerDep, settings: SettingsDep
) -> dict[str, Any]:
    """Plan many (task, scene) requests at once; results in order, an error per bad item."""
    limit = settings.plan_batch_limit
    if len(body.requests) > limit:
        raise invalid(
            ["body", "requests"], f"at most {limit} requests per batch, got {len(body.requests)}"
        )
    results: list[dict[str, Any] | None] = [None] * len(body.requests)
    by_decoder: dict[str, list[tuple[int, PlanItem]]] = {}
    for index, raw in enumerate(body.requests):
        prefix: list[str | int] = ["body", "requests", index]
        try:
            request = PlanRequest.model_validate(raw)
            item = planner.validate(request, prefix)
        except ValidationError as exc:
            fields = validation_fields(
                [{**e, "loc": (*prefix, *e["loc"])} for e in exc.errors(include_url=False)]
            )
            results[index] = _item_error(index, ApiError(422, summarize(fields), fields=fields))
            continue
        except ApiError as exc:
            results[index] = _item_error(index, exc)
            continue
        by_decoder.setdefault(planner.resolve(request.decoder), []).append((index, item))
    for decoder, entries in by_decoder.items():
        try:
            planner.require_model(decoder)
            answers = await planner.plan_many(decoder, [item for _, item in entries])
        except NoActiveModel as exc:
            # The whole batch is unanswerable only if no item can be served.
            if len(by_decoder) == 1:
                raise
            for index, _ in entries:
                results[index] = _item_error(index, exc)
            continue
        for (index, _), answer in zip(entries, answers, strict=True):
            results[index] = answer
    return {"results": results}


def _item_error(index: int, error: ApiError) -> dict[str, Any]:
    return {"index": index, **error.body()}
