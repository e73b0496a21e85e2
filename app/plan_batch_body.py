"""POST /plan/batch's body decoded with its JSON types checked in one pass (msgspec), for the
common case: every item in the plain form a detector sends.

Parsing a 1,000-scene body to dicts and lists and then checking each value's type in Python
was a third of the service's CPU for the batch; decoding it straight to these structs checks
the types as it parses, and what is left to check (known names, a box inside the image, one
object per class) reads attributes instead of dict entries. The structs accept exactly the
shape PlanRequest accepts in its plain form: unknown fields, a wrong type, NaN or a number out
of range fail the whole body, which then takes the route's usual parse (orjson, each item on
its own). JSON integers are read as floats, as PlanRequest and `Scene.from_dict` read them.
"""

from __future__ import annotations

import msgspec


class AgentIn(msgspec.Struct, forbid_unknown_fields=True):
    x: float
    y: float


class ObjectIn(msgspec.Struct, forbid_unknown_fields=True):
    cls: str = msgspec.field(name="class")
    bbox: tuple[float, float, float, float]
    # Absent or an object: `null` is not an attributes object (PlanRequest refuses it).
    attributes: dict[str, str] | msgspec.UnsetType = msgspec.UNSET


class SceneIn(msgspec.Struct, forbid_unknown_fields=True):
    objects: list[ObjectIn]
    agent: AgentIn | None = None


class RequestIn(msgspec.Struct, forbid_unknown_fields=True):
    task: str
    scene: SceneIn
    decoder: str = "auto"


class BatchIn(msgspec.Struct, forbid_unknown_fields=True):
    requests: list[RequestIn]


_DECODER = msgspec.json.Decoder(BatchIn)


def decode_batch(body: bytes) -> list[RequestIn] | None:
    """The body's requests, typed; None when any part of it is not in the plain shape."""
    try:
        return _DECODER.decode(body).requests
    except (msgspec.DecodeError, msgspec.ValidationError):
        return None
