"""The REST API's resources under /api/: jobs, tasks, scenes, annotations, generated samples,
model versions, import and export."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.base import MAX_INT, MAX_SCENE_OBJECTS, MAX_TEXT, ModelKind, Name, Strict
from app.schemas.plan import PLAN_EXAMPLE, Agent, SceneObjectIn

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
# Who annotated or reviewed: the annotations.annotator and generated_samples.reviewer columns.
Annotator = Annotated[str, Field(max_length=200)]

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
    annotator: Annotator = ""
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
    annotator: Annotator | None = None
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
    priority: float = Field(
        description="the committee's share + (1: the plan uses an object in a state no "
        "annotation of the task shows) + the doubt at a decision no annotation made in that "
        "state + 0.1 * the largest doubt."
    )
    uncertainty: float
    disagreement: float = Field(
        description="the share of a committee of AOG-LSTMs that parse it otherwise, + 1 when "
        "the Action-LSTM plans the scene otherwise."
    )
    coverage: float = Field(
        description="1: the plan uses an object in a state no annotation of the task shows; "
        "0.5: another fact, or a pair of facts, no annotation of the task holds."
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
    reviewer: Annotator = ""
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
