"""Scenes as a client sends them (parsed JSON) straight to the encoder's rows, without a Scene.

    reader = SceneReader(encoder)
    rows = reader.rows(scene_dict)  # SceneRows, or None: take Scene.from_dict's way instead

A service validates every scene of a bulk request with `Scene.from_dict` and then encodes it,
two Python loops over the same objects; `SceneReader.rows` is one. It accepts only the plain
form a detector sends: `objects` present, each with a known class at most once, a `bbox` of
four floats inside the image, attributes (if any) an object of known keys and values, and an
`agent` either absent, null or `{x, y}` of two floats inside the image. For those it returns
exactly `encoder.rows(Scene.from_dict(scene_dict))`. Anything else (an int in a box, a bad
value, an unknown field) gets None, and the caller's usual path says what is wrong.

`SceneReader.typed_rows` reads the same scenes from a typed decoder's objects (attributes
`cls`, `bbox`, `attributes`), whose JSON types the decoder checked as it parsed.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ml.domain.scene import DEFAULT_AGENT, EDGE_TOLERANCE
from ml.encode.scenes import SceneEncoder, SceneRows

_SCENE_FIELDS = frozenset(("objects", "agent"))
_AGENT_FIELDS = {"x", "y"}
_ABSENT = object()
# Valid attribute settings a reader remembers, as sent (their keys in any order, any subset):
# a domain's scenes repeat a few per class; a domain with many attributes is bounded here, and
# a setting not remembered is only read the longer way.
_KNOWN_LIMIT = 4096


_Class = tuple[int, int, dict[str, dict[str, int]], tuple[int, ...], dict[str, int]]


class SceneReader:
    """Reads plain scene dicts into `SceneRows` for one encoder (see the module docstring)."""

    def __init__(self, encoder: SceneEncoder) -> None:
        self.encoder = encoder
        vocabulary = encoder.vocabulary
        # Per class: (rank, slot, per attribute key its value -> column, the columns of the
        # defaults, and by key). The keys in the encoder's group order, as SceneEncoder.rows
        # lists a Scene's columns (Scene.from_dict gives every object all its attributes).
        self._classes: dict[str, _Class] = {}
        self.vocabulary = vocabulary
        for cls, specs in vocabulary.class_attributes.items():
            rank, slot = encoder.slot_rank[cls]
            keys = [key for key in encoder.group_keys if key in specs]
            values = {
                key: {value: encoder.value_columns[(key, value)] for value in specs[key].values}
                for key in keys
            }
            defaults = {key: values[key][specs[key].default] for key in keys}
            self._classes[cls] = (rank, slot, values, tuple(defaults.values()), defaults)
        # (class, *attribute items as given) -> the columns they set (`_columns`).
        self._known: dict[tuple, tuple[int, ...]] = {}

    def _setting(self, name: str, entry: _Class, given: dict) -> tuple[int, ...] | None:
        """The value columns an object of class `name` sets with attributes `given`, a dict
        (None unless each key and value is the class's)."""
        if not given:
            return entry[3]
        # Most objects repeat a few attribute settings: each read once per reader.
        try:
            key = (name, *given.items())
            columns = self._known.get(key)
        except TypeError:  # an unhashable value: not a name
            return None
        if columns is None:
            columns = self._columns(entry, given)
            if columns is not None and len(self._known) < _KNOWN_LIMIT:
                self._known[key] = columns
        return columns

    @staticmethod
    def _columns(entry: _Class, given: dict) -> tuple[int, ...] | None:
        """The value columns of an object of `entry`'s class given `given`; None unless each
        key and value is the class's."""
        values, defaults = entry[2], entry[4]
        columns = dict(defaults)
        for key, value in given.items():
            choices = values.get(key)
            if choices is None or type(value) is not str or value not in choices:
                return None
            columns[key] = choices[value]
        return tuple(columns.values())

    def rows(self, data: Any) -> SceneRows | None:
        """`data`'s rows if it is a plain valid scene (module docstring), else None. `data` is
        parsed JSON: its strings are `str` (a subclass of it reads as the str it equals)."""
        if type(data) is not dict or not data.keys() <= _SCENE_FIELDS:
            return None
        objects = data.get("objects")
        if type(objects) is not list:
            return None
        agent = data.get("agent")
        if agent is None:
            agent = DEFAULT_AGENT
        else:
            if type(agent) is not dict or agent.keys() != _AGENT_FIELDS:
                return None
            x, y = agent["x"], agent["y"]
            if type(x) is not float or type(y) is not float:
                return None
            if not (0.0 <= x <= 1.0 and 0.0 <= y <= 1.0):  # NaN fails these too
                return None
            agent = (x, y)
        classes, tol = self._classes, EDGE_TOLERANCE
        placed = []
        seen = set()
        for raw in objects:
            if type(raw) is not dict:
                return None
            # `class` and `bbox` must be there, `attributes` may: any other key is unknown.
            given = raw.get("attributes", _ABSENT)
            if len(raw) != (2 if given is _ABSENT else 3):
                return None
            name = raw.get("class")
            if type(name) is not str or name in seen:
                return None
            entry = classes.get(name)
            bbox = raw.get("bbox")
            if entry is None or type(bbox) is not list or len(bbox) != 4:
                return None
            x, y, w, h = bbox
            if type(x) is not float or type(y) is not float:
                return None
            if type(w) is not float or type(h) is not float:
                return None
            # Written as what must hold, so that NaN and infinities fail as well.
            if not (w > 0 and h > 0 and x >= -tol and y >= -tol):
                return None
            if not (x + w <= 1 + tol and y + h <= 1 + tol):
                return None
            rank, slot, _, defaults, _ = entry
            if given is _ABSENT:
                columns = defaults
            elif type(given) is not dict:
                return None
            else:
                columns = self._setting(name, entry, given)
                if columns is None:
                    return None
            seen.add(name)
            placed.append((rank, slot, (x, y, w, h), columns))
        placed.sort()  # canonical class order: ranks are unique, one object per class
        return SceneRows(tuple(placed), agent, self.vocabulary)

    def typed_rows(
        self, objects: Sequence[Any], agent: tuple[float, float] | None
    ) -> SceneRows | None:
        """The rows of a scene whose JSON types a typed decoder checked already: each object
        with `cls` a str, `bbox` four floats and `attributes` a str -> str dict or anything
        else for absent; `agent` (x, y) or None (absent or null). What `rows` gives of the same
        scene as parsed JSON, and None where it gives None, but for JSON integers in place of
        floats: a typed decoder reads them as floats, as the per-item path reads them."""
        if agent is None:
            agent = DEFAULT_AGENT
        elif not (0.0 <= agent[0] <= 1.0 and 0.0 <= agent[1] <= 1.0):  # NaN fails these too
            return None
        classes, tol = self._classes, EDGE_TOLERANCE
        placed = []
        seen = set()
        for raw in objects:
            name = raw.cls
            entry = classes.get(name)
            if entry is None or name in seen:
                return None
            bbox = raw.bbox
            x, y, w, h = bbox
            # Written as what must hold, so that NaN and infinities fail as well.
            if not (w > 0 and h > 0 and x >= -tol and y >= -tol):
                return None
            if not (x + w <= 1 + tol and y + h <= 1 + tol):
                return None
            given = raw.attributes
            columns = self._setting(name, entry, given) if type(given) is dict else entry[3]
            if columns is None:
                return None
            seen.add(name)
            placed.append((entry[0], entry[1], bbox, columns))
        placed.sort()  # canonical class order: ranks are unique, one object per class
        return SceneRows(tuple(placed), agent, self.vocabulary)
