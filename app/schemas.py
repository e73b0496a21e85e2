"""Pydantic request/response models of the HTTP API (POST /plan and the REST API under /api/).

Naming: `XCreate` (request to create), `XUpdate` (request to change), `XPublic` (one in a
response), `XsPublic(data, count)` (a page of them). Every string is bounded, every list has a
maximum length and every float must be finite, so a hostile body is a 422, never a 500.
The domain rules (known task, class, attribute and value, one object per class, bbox inside the
image) are checked by `ml.domain.scene` and reported as 422 with its messages.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import Path
from pydantic import BaseModel, ConfigDict, Field, SkipValidation

# The most items POST /plan/batch takes in one request (documented in docs/api.md).
PLAN_BATCH_LIMIT = 1000
# The most objects a scene may list; the household domain allows one per class (11), and a
# longer list is refused with the domain's "duplicate class" message, not a size error.
MAX_SCENE_OBJECTS = 64
MAX_NAME = 64  # task, class, attribute and value names
MAX_TEXT = 2000  # free text (job logs are not taken from clients)
MAX_PAGE = 200
# Ids and versions fit a 32-bit column on every backend (PostgreSQL INTEGER): a larger number
# is a 422, not a database overflow.
MAX_INT = 2**31 - 1

Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME)]
IdPath = Annotated[int, Path(ge=1, le=MAX_INT, description="The row's id.")]
VersionPath = Annotated[int, Path(ge=1, le=MAX_INT, description="The version number.")]
Decoder = Literal["constrained", "greedy", "aog"]
# What a request may ask for: a decoder, or `auto` (the one better on val, app/decoder_choice.py).
RequestDecoder = Literal["auto", "constrained", "greedy", "aog"]
ModelKind = Literal["aog_lstm", "action_lstm"]


class Strict(BaseModel):
    """Base of request bodies: unknown fields are refused, NaN and infinity too.

    Strict types: `true` is not a number and `"1"` not an int (schemathesis found `"y": false`
    accepted as 0.0); JSON integers still count as floats.
    """

    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, populate_by_name=True, strict=True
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
    attributes: Annotated[dict[Name, Name], Field(max_length=16)] = Field(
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


# --- errors ------------------------------------------------------------------------------------


class FieldError(BaseModel):
    loc: list[str | int] = Field(description='Where, e.g. `["body", "scene", "objects", 0]`.')
    msg: str
    allowed: list[str] | None = Field(default=None, description="The allowed values, if few.")


class ErrorBody(BaseModel):
    code: str = Field(description="e.g. `invalid_request`, `not_found`, `conflict`.")
    message: str
    fields: list[FieldError] = Field(default_factory=list)
    detail: dict[str, Any] | None = Field(
        default=None, description="Extra data, e.g. the current version on a 409."
    )


class ErrorResponse(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "error": {
                        "code": "invalid_request",
                        "message": "scene.objects[0].class: unknown class 'mug'",
                        "fields": [
                            {
                                "loc": ["body", "scene", "objects", 0, "class"],
                                "msg": "unknown class 'mug'",
                                "allowed": ["cup", "pot", "water_dispenser"],
                            }
                        ],
                    }
                }
            ]
        }
    )

    error: ErrorBody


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


class Readiness(BaseModel):
    ready: bool
    database: bool
    models: dict[str, int | None] = Field(
        description="Active version loaded per model kind (null: none)."
    )
    problems: list[str] = Field(default_factory=list)


# --- pages of the REST API ---------------------------------------------------------------------

Limit = Annotated[int, Field(ge=1, le=MAX_PAGE, description=f"Page size (1..{MAX_PAGE}).")]
Offset = Annotated[int, Field(ge=0, le=10_000_000, description="Rows to skip.")]
IdQuery = Annotated[int, Field(ge=1, le=MAX_INT)]
VersionQuery = Annotated[
    int, Field(ge=0, le=MAX_INT, description="Refuse if the row's version is not this one.")
]


# --- jobs --------------------------------------------------------------------------------------

JobKind = Literal[
    "train_aog_lstm",
    "generate_samples",
    "train_action_lstm",
    "score_samples",
    "evaluate",
    "pipeline",
]
JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class JobCreate(Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"kind": "pipeline"},
                {"kind": "train_action_lstm", "params": {"epochs": 50}},
            ]
        }
    )

    kind: JobKind
    params: Annotated[dict[Name, Any], Field(max_length=32)] = Field(
        default_factory=dict, description="The kind's parameters (defaults filled in)."
    )
    allow_parallel: bool = Field(
        default=False, description="Run even if a job of this kind is queued or running."
    )
    priority: int = Field(default=0, ge=-100, le=100, description="Higher runs first.")


class JobLogPublic(BaseModel):
    id: int
    attempt: int
    at: datetime
    level: str
    message: str


class JobPublic(BaseModel):
    id: int
    kind: str
    state: JobState
    params: dict[str, Any]
    priority: int
    attempts: int
    max_attempts: int
    cancel_requested: bool
    progress: dict[str, Any] = Field(
        description="`step`, `total`, `stage`, `loss`, `metrics`, `history` (the curve)."
    )
    fraction: float | None = Field(description="step / total, when known.")
    elapsed_s: float | None = Field(description="Seconds since it started (to its end).")
    eta_s: float | None = Field(description="Estimated seconds left (running jobs).")
    result: dict[str, Any] | None
    error: str | None
    worker_id: str | None
    created_by: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobDetail(JobPublic):
    log: list[JobLogPublic] = Field(
        description="Log lines oldest first, up to 500 after `log_after` (pass the last id seen)."
    )


class JobsPublic(BaseModel):
    data: list[JobPublic]
    count: int


# --- tasks -------------------------------------------------------------------------------------


class OrNodePublic(BaseModel):
    index: int = Field(description="The node's number (depth-first pre-order, root = 0).")
    id: str
    label: str
    branches: list[str] = Field(description="Each branch's label, in branch-index order.")


class TaskPublic(BaseModel):
    index: int = Field(description="The paper's task number (1-based).")
    name: str
    title: str
    seen: bool = Field(description="False: no human annotations; learnt from generated samples.")
    version: int = Field(description="The current AOG version (new annotations use it).")
    annotations: int
    generated_samples: int


class TaskDetail(TaskPublic):
    aog: dict[str, Any] = Field(description="The AOG: `{root, nodes: [{id, type, ...}]}`.")
    or_nodes: list[OrNodePublic] = Field(description="Every or-node, in depth-first order.")
    parses: int = Field(description="How many complete parses the AOG has.")


class TasksPublic(BaseModel):
    data: list[TaskPublic]
    count: int


# --- scenes ------------------------------------------------------------------------------------

Split = Literal["train", "val", "test", "test_unseen", "pool"]
SceneSort = Literal["id", "-id", "created_at", "-created_at", "updated_at", "-updated_at", "name"]
Text = Annotated[str, Field(max_length=300)]

SCENE_EXAMPLE: dict[str, Any] = {
    "name": "kitchen 1",
    "split": "pool",
    "objects": PLAN_EXAMPLE["scene"]["objects"],
    "agent": {"x": 0.5, "y": 1.0},
}


class SceneCreate(Strict):
    model_config = ConfigDict(json_schema_extra={"examples": [SCENE_EXAMPLE]})

    name: Text = ""
    split: Split = "pool"
    task: Name | None = Field(default=None, description="The task it was collected for, if one.")
    objects: Annotated[list[SceneObjectIn], Field(max_length=MAX_SCENE_OBJECTS)] = Field(
        default_factory=list
    )
    agent: Agent | None = None


class SceneUpdate(Strict):
    model_config = ConfigDict(
        json_schema_extra={"examples": [{"version": 3, "objects": SCENE_EXAMPLE["objects"]}]}
    )

    version: int = Field(ge=0, le=MAX_INT, description="The version the edit started from.")
    name: Text | None = None
    split: Split | None = None
    task: Name | None = Field(default=None, description='"" clears it.')
    objects: Annotated[list[SceneObjectIn], Field(max_length=MAX_SCENE_OBJECTS)] | None = Field(
        default=None, description="Replaces all objects."
    )
    agent: Agent | None = None


class SceneObjectPublic(BaseModel):
    model_config = ConfigDict(populate_by_name=True)

    class_: str = Field(alias="class")
    bbox: list[float]
    attributes: dict[str, str]


class ScenePublic(BaseModel):
    id: int
    external_id: str | None
    name: str
    image_url: str | None = Field(description="GET it for the image (none: no image).")
    width: int | None
    height: int | None
    split: str
    source: str
    task: str | None
    version: int
    created_at: datetime | None
    updated_at: datetime | None
    objects: list[SceneObjectPublic]
    agent: Agent


class ScenesPublic(BaseModel):
    data: list[ScenePublic]
    count: int


# --- annotations -------------------------------------------------------------------------------

Choices = Annotated[list[Annotated[int, Field(ge=0, le=1000)]], Field(max_length=500)]
Plan = Annotated[list[Annotated[str, Field(max_length=200)]], Field(max_length=500)]


class AnnotationCreate(Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [{"scene_id": 1, "task": "pour_water", "choices": [0, 0, 1, 0, 0, 0]}]
        }
    )

    scene_id: int = Field(ge=1, le=MAX_INT)
    task: Name
    choices: Choices | None = Field(
        default=None, description="One branch index per visited or-node, in depth-first order."
    )
    plan: Plan | None = Field(
        default=None, description='Instead of choices: the plan, e.g. ["move_to(cup)", ...].'
    )
    annotator: Text = ""
    comment: Annotated[str, Field(max_length=MAX_TEXT)] = ""
    version: int | None = Field(
        default=None,
        ge=0,
        le=MAX_INT,
        description="To overwrite an existing one: the version read (else 409).",
    )


class AnnotationUpdate(Strict):
    version: int = Field(ge=0, le=MAX_INT, description="The version the edit started from.")
    choices: Choices | None = None
    plan: Plan | None = None
    annotator: Text | None = None
    comment: Annotated[str, Field(max_length=MAX_TEXT)] | None = None


class AnnotationPublic(BaseModel):
    id: int
    scene_id: int
    task: str
    task_version: int = Field(description="The AOG version its choices are read with.")
    choices: list[int]
    plan: list[str] = Field(description='The plan the choices yield, e.g. ["move_to(cup)"].')
    feasible: bool
    annotator: str
    comment: str
    source: str
    version: int
    created_at: datetime | None
    updated_at: datetime | None


class AnnotationsPublic(BaseModel):
    data: list[AnnotationPublic]
    count: int


# --- generated samples -------------------------------------------------------------------------

ReviewState = Literal["pending", "accepted", "corrected", "rejected"]
Ranking = Literal["priority", "uncertainty", "disagreement", "coverage", "random"]


class SampleScores(BaseModel):
    priority: float = Field(description="disagreement + coverage + uncertainty / the largest.")
    uncertainty: float
    disagreement: float = Field(description="1: the Action-LSTM plans the scene otherwise.")
    coverage: float = Field(
        description="1: a fact no annotation of the task holds; 0.5: a new combination of two."
    )


class SamplePublic(BaseModel):
    id: int
    scene_id: int
    task: str
    model_version_id: int | None
    job_id: int | None
    choices: list[int]
    distributions: list[list[float]] = Field(description="Per or-node: p of each branch.")
    plan: list[str]
    feasible: bool
    uncertainty: float = Field(description="Mean entropy (nats) of its or-node distributions.")
    scores: SampleScores
    reasons: list[str] = Field(description="Why it is in the queue, in words.")
    review_state: ReviewState
    reviewer: str | None
    reviewed_at: datetime | None
    annotation_id: int | None = Field(description="The annotation a correction became.")
    version: int
    created_at: datetime | None


class SamplesPublic(BaseModel):
    data: list[SamplePublic]
    count: int


class SampleReview(Strict):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {"action": "accept"},
                {"action": "correct", "choices": [0, 1, 0, 0, 0, 1]},
                {"action": "reject", "comment": "the box is wrong"},
            ]
        }
    )

    action: Literal["accept", "correct", "reject"]
    choices: Choices | None = Field(default=None, description="The right choices (correct).")
    reviewer: Text = ""
    comment: Annotated[str, Field(max_length=MAX_TEXT)] = ""
    version: int | None = Field(
        default=None,
        ge=0,
        le=MAX_INT,
        description="To review a reviewed sample again: the version read.",
    )


class SampleReviewed(SamplePublic):
    annotation: AnnotationPublic | None = Field(
        description="For a correction: the annotation it made, with the plan its choices yield."
    )


# --- model versions ----------------------------------------------------------------------------


class ModelVersionPublic(BaseModel):
    id: int
    kind: ModelKind
    version: int
    active: bool
    loaded: bool = Field(description="This process serves it now.")
    checksum: str
    size_bytes: int
    domain_hash: str
    config: dict[str, Any]
    data_ids: dict[str, Any] = Field(description="How many annotations/samples it saw.")
    metrics: dict[str, Any] = Field(description="Per split: the paper's metrics and ours.")
    job_id: int | None
    created_at: datetime | None
    activated_at: datetime | None


class ModelVersionDetail(ModelVersionPublic):
    history: list[Any] = Field(description="The training curve.")


class ModelVersionsPublic(BaseModel):
    data: list[ModelVersionPublic]
    count: int


# --- import / export ---------------------------------------------------------------------------


class RejectedRow(BaseModel):
    row: int | str = Field(description="The JSONL line number, or the COCO element.")
    reason: str


class ImportReportPublic(BaseModel):
    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "created": 214,
                    "updated": 0,
                    "unchanged": 0,
                    "annotations": 214,
                    "rejected": [{"row": 17, "reason": "scene.objects[1].class: unknown class"}],
                }
            ]
        }
    )

    created: int
    updated: int
    unchanged: int
    annotations: int
    rejected: list[RejectedRow] = Field(description="Every row that was skipped, and why.")


# --- the domain: tasks and vocabulary a user edits (admin only) --------------------------------

TaskName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_]*$", max_length=100)]
TaskTitle = Annotated[str, Field(min_length=1, max_length=300, pattern=r'^[^"\n\r]*$')]
AogText = Annotated[
    str,
    Field(
        min_length=1,
        max_length=200_000,
        description="The AOG in the text notation (docs/domains.md): macro lines, then the "
        'task\'s graph (`Task(A[ ... ])`) or a `task N name "title" seen = ...` statement.',
    ),
]


class DomainProblem(BaseModel):
    file: str = Field(description="`aog` or `vocabulary` for text sent in the request.")
    line: int = Field(description="1-based; 0 where the problem has no single line.")
    column: int
    message: str


class DomainValidate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    aog: AogText | None = None
    vocabulary: dict[str, Any] | None = Field(
        default=None, description="A vocabulary to check (and to check `aog` against)."
    )
    task: TaskName | None = Field(
        default=None,
        description="Check `aog` as a new version of this task: the answer says how many of its "
        "annotations the new graph still yields the plan of.",
    )


class DomainValidation(BaseModel):
    valid: bool
    problems: list[DomainProblem]
    parses: int | None = Field(default=None, description="Parses of the AOG when it is valid.")
    aog: dict[str, Any] | None = Field(default=None, description="The storage form, to draw.")
    annotations: dict[str, int] | None = Field(
        default=None, description="{annotations, carried_over, not_carried_over} with `task`."
    )


class TaskCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: TaskName
    title: TaskTitle
    seen: bool = Field(default=False, description="Whether people annotate it (default no).")
    index: int | None = Field(default=None, ge=1, le=10_000, description="default: the next")
    aog: AogText


class TaskUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    version: int = Field(ge=1, description="The version the edit started from (else 409).")
    aog: AogText
    title: TaskTitle | None = None
    seen: bool | None = None


class TaskSaved(TaskDetail):
    created: bool = Field(description="Whether this save made a new AOG version.")
    carried: dict[str, int] = Field(
        description="{annotations, carried_over, not_carried_over}: annotations stay on their "
        "version; training reads those whose plan the new AOG still yields."
    )
    message: str


class VocabularyUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    actions: list[str]
    objects: list[str]
    classes: dict[str, dict[str, list[str]] | None]


class DomainPublic(BaseModel):
    name: str
    domain_hash: str
    vocabulary: dict[str, Any]
    tasks: list[TaskPublic]
