"""POST /plan/batch's body decoded with its JSON types checked in one pass (msgspec), for the
common case: every item in the plain form a detector sends.

Decoded straight to these structs, a bulk body's types are checked as it is parsed (in C),
and what is left to check in Python (known names, a box inside the image, one object per
class) reads attributes instead of looking up and type-checking dict entries: a 1,000-scene
body is read in about two thirds of the CPU that parsing it to dicts and lists and then
checking them takes (docs/benchmarks.md, eighth pass). The structs accept exactly the shape
PlanRequest accepts in its plain form: an unknown field, a wrong type, `null` where an object
is due, NaN or a number out of range fails the whole body, which then takes the route's usual
parse (orjson, each item on its own). JSON integers are read as floats, as PlanRequest and
`Scene.from_dict` read them. Every body these structs accept, orjson accepts too (the same
number range, UTF-8 and escapes), which the route relies on for the items it reads the usual
way.
"""

from __future__ import annotations

import msgspec


class TypedAgent(msgspec.Struct, forbid_unknown_fields=True):
    x: float
    y: float


class TypedObject(msgspec.Struct, forbid_unknown_fields=True):
    cls: str = msgspec.field(name="class")
    bbox: tuple[float, float, float, float]
    # Absent or an object: `null` is not an attributes object (PlanRequest refuses it).
    attributes: dict[str, str] | msgspec.UnsetType = msgspec.UNSET


class TypedScene(msgspec.Struct, forbid_unknown_fields=True):
    objects: list[TypedObject]
    agent: TypedAgent | None = None


class TypedRequest(msgspec.Struct, forbid_unknown_fields=True):
    task: str
    scene: TypedScene
    decoder: str = "auto"


class TypedBatch(msgspec.Struct, forbid_unknown_fields=True):
    requests: list[TypedRequest]


_DECODER = msgspec.json.Decoder(TypedBatch)


def decode_batch(body: bytes) -> list[TypedRequest] | None:
    """The body's requests, typed; None when any part of it is not in the plain shape."""
    try:
        return _DECODER.decode(body).requests
    except (msgspec.DecodeError, msgspec.ValidationError, UnicodeDecodeError):
        return None
