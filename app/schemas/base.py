"""What the request and response models share: bounds, the strict request base, the error
shape and paging (see app.schemas for the naming)."""

from __future__ import annotations

from typing import Annotated, Any, Literal, get_args

from fastapi import Path
from pydantic import BaseModel, ConfigDict, Field

# The most items POST /plan/batch takes in one request (documented in docs/api.md).
PLAN_BATCH_LIMIT = 1000
# The most objects a scene may list; the household domain allows one per class (11), and a
# longer list is refused with the domain's "duplicate class" message, not a size error.
MAX_SCENE_OBJECTS = 64
MAX_NAME = 64  # task, class, attribute and value names
MAX_ATTRIBUTES = 16  # attributes of one scene object
MAX_TEXT = 2000  # free text (job logs are not taken from clients)
MAX_PAGE = 200
# Ids and versions fit a 32-bit column on every backend (PostgreSQL INTEGER): a larger number
# is a 422, not a database overflow.
MAX_INT = 2**31 - 1

Name = Annotated[str, Field(min_length=1, max_length=MAX_NAME)]
IdPath = Annotated[int, Path(ge=1, le=MAX_INT, description="The row's id.")]
VersionPath = Annotated[int, Path(ge=1, le=MAX_INT, description="The version number.")]
# Spelled out for OpenAPI and type checkers; tests/test_model_registry.py holds them equal to
# ml.models.DECODERS and ml.models.SERVED_KINDS.
Decoder = Literal["constrained", "greedy", "aog"]
# What a request may ask for: a decoder, or `auto` (the one better on val, app/decoder_choice.py).
RequestDecoder = Literal["auto", "constrained", "greedy", "aog"]
REQUEST_DECODERS = frozenset(get_args(RequestDecoder))
ModelKind = Literal["aog_lstm", "action_lstm"]


class Strict(BaseModel):
    """Base of request bodies: unknown fields are refused, NaN and infinity too.

    Strict types: `true` is not a number and `"1"` not an int (schemathesis found `"y": false`
    accepted as 0.0); JSON integers still count as floats.
    """

    model_config = ConfigDict(
        extra="forbid", allow_inf_nan=False, populate_by_name=True, strict=True
    )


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


# --- pages of the REST API ---------------------------------------------------------------------

Limit = Annotated[int, Field(ge=1, le=MAX_PAGE, description=f"Page size (1..{MAX_PAGE}).")]
Offset = Annotated[int, Field(ge=0, le=10_000_000, description="Rows to skip.")]
IdQuery = Annotated[int, Field(ge=1, le=MAX_INT)]
VersionQuery = Annotated[
    int, Field(ge=0, le=MAX_INT, description="Refuse if the row's version is not this one.")
]
