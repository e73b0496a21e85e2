"""One row of a JSONL import, with the API's bounds on every string and list.

A row is checked against this before anything else is done with it (before its image is read,
and outside the import's write transaction), so a row that would be refused by POST /api/scenes
or POST /api/annotations is refused here too, and no row can carry a list long enough to keep
the write lock busy. Unknown keys are ignored: rows from `aogplan data build` carry
`image_size`, exports carry `name`, `annotator` and `comment`.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.schemas.base import MAX_INT, MAX_SCENE_OBJECTS, MAX_TEXT, Name
from app.schemas.plan import Agent, SceneObjectIn
from app.schemas.resources import Annotator, Choices, Plan, Split, Text

# The columns these land in (app.models.tables): scenes.external_id, scenes.image, *.source.
ExternalId = Annotated[str, Field(min_length=1, max_length=200)]
ImagePath = Annotated[str, Field(min_length=1, max_length=500)]
Source = Annotated[str, Field(max_length=50)]
ImageSize = Annotated[list[Annotated[int, Field(ge=1, le=100_000)]], Field(max_length=2)]


class ImportScene(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True)

    objects: Annotated[list[SceneObjectIn], Field(max_length=MAX_SCENE_OBJECTS)] = Field(
        default_factory=list
    )
    agent: Agent | None = None


class ImportRow(BaseModel):
    model_config = ConfigDict(extra="ignore", allow_inf_nan=False, strict=True)

    id: ExternalId | None = None
    split: Split | None = None
    task: Name | None = None
    scene: ImportScene
    image: ImagePath | None = None
    image_size: (
        Annotated[list[Annotated[int, Field(ge=1, le=100_000)]], Field(max_length=2)] | None
    ) = None
    choices: Choices | None = None
    plan: Plan | None = None
    feasible: bool | None = None
    source: Source | None = None
    name: Text | None = None
    annotator: Annotator | None = None
    comment: Annotated[str, Field(max_length=MAX_TEXT)] | None = None
    # The versions an export read: an API client's re-import that changes a stored scene or
    # annotation must name them (app.storage.transfer.ImportRules).
    scene_version: Annotated[int, Field(ge=0, le=MAX_INT)] | None = None
    annotation_version: Annotated[int, Field(ge=0, le=MAX_INT)] | None = None

    @field_validator("id", mode="before")
    @classmethod
    def _id_as_text(cls, value: object) -> object:
        # A number names a scene as well as its digits do (`"id": 17` is `"id": "17"`).
        return str(value) if isinstance(value, int) and not isinstance(value, bool) else value
