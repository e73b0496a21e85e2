"""The domain a user edits (admin only): its tasks' AOGs and its vocabulary."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.resources import TaskDetail, TaskPublic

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
