"""The planning contract (docs/api.md): POST /plan, POST /plan/batch, and the health checks."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SkipValidation

from app.schemas.base import (
    MAX_ATTRIBUTES,
    MAX_SCENE_OBJECTS,
    PLAN_BATCH_LIMIT,
    Decoder,
    ErrorBody,
    ModelKind,
    Name,
    RequestDecoder,
    Strict,
)

# --- POST /plan --------------------------------------------------------------------------------

PLAN_EXAMPLE: dict[str, Any] = {
    "task": "pour_water",
    "scene": {
        "objects": [
            {"class": "cup", "bbox": [0.10, 0.50, 0.08, 0.12], "attributes": {"content": "water"}},
            {"class": "pot", "bbox": [0.60, 0.40, 0.15, 0.20]},
        ],
        "agent": {"x": 0.5, "y": 1.0},
    },
    "decoder": "auto",
}


class SceneObjectIn(Strict):
    class_: Name = Field(alias="class", description="A scene class of the domain, e.g. `cup`.")
    bbox: Annotated[list[float], Field(min_length=4, max_length=4)] = Field(
        description="`[x, y, w, h]` normalized to the image (0..1), origin top-left; "
        "w, h > 0 and the box inside the image."
    )
    attributes: Annotated[dict[Name, Name], Field(max_length=MAX_ATTRIBUTES)] = Field(
        default_factory=dict,
        description='Initial states, e.g. `{"content": "water"}`; omitted ones take the '
        "class's default (its first value).",
    )


class Agent(Strict):
    x: float = Field(description="Normalized x of the robot (0..1).")
    y: float = Field(description="Normalized y of the robot (0..1).")


class SceneIn(Strict):
    objects: Annotated[list[SceneObjectIn], Field(max_length=MAX_SCENE_OBJECTS)]
    agent: Agent | None = Field(default=None, description="Default `{x: 0.5, y: 1.0}`.")


class PlanRequest(Strict):
    model_config = ConfigDict(json_schema_extra={"examples": [PLAN_EXAMPLE]})

    task: Name = Field(description="A task name, e.g. `pour_water` (GET /api/tasks lists them).")
    scene: SceneIn
    decoder: RequestDecoder = Field(
        default="auto",
        description="`auto` (the default: `constrained` or `aog`, whichever model is better "
        "on val, ties to the Action-LSTM; the response names the one that answered), "
        "`constrained` (Action-LSTM, AOG-constrained; always a valid parse), "
        "`greedy` (Action-LSTM, the paper's decoding) or `aog` (the AOG-LSTM's parse).",
    )


class PlanStep(BaseModel):
    action: str
    object: str
    p: float = Field(description="The model's probability of this step.")


class ModelRef(BaseModel):
    kind: ModelKind
    version: int


PLAN_RESPONSE_EXAMPLE: dict[str, Any] = {
    "task": "pour_water",
    "feasible": True,
    "plan": [
        {"action": "move_to", "object": "cup", "p": 0.99},
        {"action": "grasp", "object": "cup", "p": 0.98},
    ],
    "valid_parse": True,
    "decoder": "constrained",
    "model": {"kind": "action_lstm", "version": 3},
}


class PlanResponse(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [PLAN_RESPONSE_EXAMPLE]})

    task: str
    feasible: bool = Field(description="False: the plan is `[task_fail(task_fail)]`.")
    plan: list[PlanStep]
    valid_parse: bool = Field(description="Whether the plan is a parse of the task's AOG.")
    decoder: Decoder = Field(description="The decoder that answered (`auto` resolved).")
    model: ModelRef


class PlanBatchRequest(Strict):
    model_config = ConfigDict(
        json_schema_extra={"examples": [{"requests": [PLAN_EXAMPLE, PLAN_EXAMPLE]}]}
    )

    # Items are validated one by one in the route (an invalid item gets its own error in
    # `results` instead of failing the batch): here they are kept as sent, documented as
    # PlanRequest.
    requests: Annotated[
        list[SkipValidation[PlanRequest]],
        Field(min_length=1, max_length=PLAN_BATCH_LIMIT),
    ] = Field(description=f"Up to {PLAN_BATCH_LIMIT} POST /plan bodies.")


class PlanItemError(BaseModel):
    index: int = Field(description="The item's position in `requests`.")
    error: ErrorBody


class PlanBatchResponse(BaseModel):
    results: list[PlanResponse | PlanItemError] = Field(
        description="One per request, in order: a plan, or that item's error."
    )


# --- health ------------------------------------------------------------------------------------


class Health(BaseModel):
    status: Literal["ok"] = "ok"


class PlannerProcesses(BaseModel):
    configured: int = Field(description="AOGPLAN_PLAN_WORKERS, as resolved")
    running: int
    lost: int = Field(
        description="died or failed since the service started (a later bulk batch replaces them)"
    )


class Readiness(BaseModel):
    ready: bool
    database: bool
    models: dict[str, int | None] = Field(
        description="Active version loaded per model kind (null: none)."
    )
    planner_processes: PlannerProcesses | None = Field(
        default=None,
        description="The processes that plan large POST /plan/batch chunks beside the "
        "service (they start with the first such batch; none running is still ready).",
    )
    problems: list[str] = Field(default_factory=list)
