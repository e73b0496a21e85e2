"""POST /plan/batch's plain items: read straight to the encoder's rows (`PlanService.plain_item`)
they must give what the per-item path (PlanRequest, then `PlanService.validate`) gives: the
same task, decoder and scene tensors for every item it accepts, and it must accept nothing that
path refuses. The same of the items the typed decoder reads (app.plan_batch_body,
`PlanService.typed_item`). Through the API: the same answers, byte for byte, as FastAPI's
handler and the per-item path give (json's parse, PlanRequest, `validate`)."""

from __future__ import annotations

import copy
import json
import math
from dataclasses import fields
from typing import Any

import numpy as np
import torch
from api_helpers import api_client, make_settings, prepare_database, register_model
from pydantic import ValidationError

from app.errors import ApiError
from app.plan_batch_body import decode_batch
from app.planning import PlanService
from app.schemas import PlanRequest
from ml.encode.scenes import SceneEncoder
from ml.household import load_household
from ml.household.generator import generate

DOMAIN = load_household()


class NoModels:
    def get(self, kind: str) -> None:
        return None


def plain_bodies(n: int, seed: int) -> list[dict]:
    """Valid /plan bodies as a detector sends them (floats, every field spelled out or not)."""
    rng = np.random.default_rng(seed)
    tasks = list(DOMAIN.tasks.values())
    out = []
    for i in range(n):
        task = tasks[i % len(tasks)]
        scene = generate(task, rng)[0].to_dict()
        for obj in scene["objects"]:
            if rng.random() < 0.3:  # omitted attributes take the class's defaults
                obj.pop("attributes")
            elif rng.random() < 0.3 and obj["attributes"]:
                obj["attributes"].pop(next(iter(obj["attributes"])))
        if rng.random() < 0.3:
            scene.pop("agent")
        elif rng.random() < 0.2:
            scene["agent"] = None
        body: dict[str, Any] = {"task": task.name, "scene": scene}
        if rng.random() < 0.8:
            body["decoder"] = ("auto", "constrained", "greedy", "aog")[i % 4]
        out.append(body)
    return out


def _objects(body: dict) -> list[dict]:
    return body["scene"]["objects"]


# Each takes a valid body and makes it something else: often invalid, sometimes valid in a
# form the plain reader leaves to the per-item path (an int in a box, missing agent.y).
MUTATIONS = {
    "bbox int": lambda b, r: _objects(b)[0]["bbox"].__setitem__(0, 0),
    "bbox bool": lambda b, r: _objects(b)[0]["bbox"].__setitem__(1, True),
    "bbox str": lambda b, r: _objects(b)[0]["bbox"].__setitem__(2, "0.1"),
    "bbox nan": lambda b, r: _objects(b)[0]["bbox"].__setitem__(0, math.nan),
    "bbox inf": lambda b, r: _objects(b)[0]["bbox"].__setitem__(2, math.inf),
    "bbox negative": lambda b, r: _objects(b)[0]["bbox"].__setitem__(0, -0.01),
    "bbox zero width": lambda b, r: _objects(b)[0]["bbox"].__setitem__(2, 0.0),
    "bbox past the edge": lambda b, r: _objects(b)[0].__setitem__(
        "bbox", [0.5, 0.5, 0.5 + 2e-6, 0.1]
    ),
    "bbox on the edge": lambda b, r: _objects(b)[0].__setitem__(
        "bbox", [0.5, 0.5, 0.5 + 5e-7, 0.1]
    ),
    "bbox short": lambda b, r: _objects(b)[0]["bbox"].pop(),
    "bbox long": lambda b, r: _objects(b)[0]["bbox"].append(0.1),
    "bbox null": lambda b, r: _objects(b)[0].__setitem__("bbox", None),
    "bbox missing": lambda b, r: _objects(b)[0].pop("bbox"),
    "class unknown": lambda b, r: _objects(b)[0].__setitem__("class", "mug"),
    "class int": lambda b, r: _objects(b)[0].__setitem__("class", 3),
    "class list": lambda b, r: _objects(b)[0].__setitem__("class", ["cup"]),
    "class missing": lambda b, r: _objects(b)[0].pop("class"),
    "class alias": lambda b, r: _objects(b)[0].__setitem__("class_", _objects(b)[0].pop("class")),
    "class twice": lambda b, r: _objects(b).append(copy.deepcopy(_objects(b)[0])),
    "object field": lambda b, r: _objects(b)[0].__setitem__("score", 0.9),
    "object not a dict": lambda b, r: _objects(b).__setitem__(0, "cup"),
    "attributes null": lambda b, r: _objects(b)[0].__setitem__("attributes", None),
    "attributes list": lambda b, r: _objects(b)[0].__setitem__("attributes", []),
    "attributes empty": lambda b, r: _objects(b)[0].__setitem__("attributes", {}),
    "attribute unknown": lambda b, r: (
        _objects(b)[0].setdefault("attributes", {}).update(colour="red")
    ),
    "attribute value unknown": lambda b, r: _set_attribute(b, "no such value"),
    "attribute value int": lambda b, r: _set_attribute(b, 1),
    "attribute value list": lambda b, r: _set_attribute(b, ["on"]),
    "attribute value dict": lambda b, r: _set_attribute(b, {"on": True}),
    "attributes reordered": lambda b, r: [
        o.__setitem__("attributes", dict(reversed(o["attributes"].items())))
        for o in _objects(b)
        if "attributes" in o
    ],
    "attribute other value": lambda b, r: _set_attribute(b, None, other=True),
    "agent missing y": lambda b, r: b["scene"].__setitem__("agent", {"x": 0.5}),
    "agent field": lambda b, r: b["scene"].__setitem__("agent", {"x": 0.5, "y": 1.0, "z": 0.0}),
    "agent int": lambda b, r: b["scene"].__setitem__("agent", {"x": 0, "y": 1.0}),
    "agent outside": lambda b, r: b["scene"].__setitem__("agent", {"x": 0.5, "y": 1.5}),
    "agent nan": lambda b, r: b["scene"].__setitem__("agent", {"x": math.nan, "y": 1.0}),
    "agent list": lambda b, r: b["scene"].__setitem__("agent", [0.5, 1.0]),
    "scene field": lambda b, r: b["scene"].__setitem__("image", "x.png"),
    "scene objects missing": lambda b, r: b["scene"].pop("objects"),
    "scene objects empty": lambda b, r: b["scene"].__setitem__("objects", []),
    "scene objects dict": lambda b, r: b["scene"].__setitem__("objects", {}),
    "scene null": lambda b, r: b.__setitem__("scene", None),
    "task unknown": lambda b, r: b.__setitem__("task", "fly"),
    "task int": lambda b, r: b.__setitem__("task", 7),
    "task missing": lambda b, r: b.pop("task"),
    "decoder unknown": lambda b, r: b.__setitem__("decoder", "beam"),
    "decoder null": lambda b, r: b.__setitem__("decoder", None),
    "body field": lambda b, r: b.__setitem__("priority", 1),
}


def _set_attribute(body: dict, value: Any, other: bool = False) -> None:
    """Set an attribute of the first object that has one (to another class's value if
    `other`)."""
    for obj in _objects(body):
        specs = DOMAIN.vocabulary.class_attributes[obj["class"]]
        if specs:
            key = next(iter(specs))
            if other:
                mine = set(specs[key].values)
                value = next(
                    (
                        v
                        for _, values in DOMAIN.vocabulary.feature_groups
                        for v in values
                        if v not in mine
                    ),
                    "none",
                )
            obj.setdefault("attributes", {})[key] = value
            return


def varied_bodies(n: int, seed: int) -> list[tuple[str, Any]]:
    """(what was done, body): plain bodies, and bodies with one or two mutations each."""
    rng = np.random.default_rng(seed)
    names = sorted(MUTATIONS)
    out: list[tuple[str, Any]] = []
    for i, body in enumerate(plain_bodies(n, seed)):
        done = []
        if i % 3:  # two in three mutated
            for name in rng.choice(names, size=1 + int(rng.random() < 0.3), replace=False):
                try:
                    MUTATIONS[str(name)](body, rng)
                except (IndexError, KeyError, TypeError, AttributeError):
                    continue  # the first mutation took away what the second changes
                done.append(str(name))
        out.append(("+".join(done) or "plain", body))
    return out


def per_item(service: PlanService, raw: Any) -> Any:
    """What the per-item path makes of `raw`: (item, decoder) or the error it raises."""
    try:
        request = PlanRequest.model_validate(raw)
        item = service.validate(request, scene_dict=raw["scene"])
    except (ValidationError, ApiError) as exc:
        return exc
    return item, service.resolve(request.decoder)


def counted_reads(monkeypatch: Any, reader: str) -> list[bool]:
    """Patch PlanService's `reader` (plain_item, typed_item) to record, per call, whether it
    read the item; the list it fills."""
    reads: list[bool] = []
    original = getattr(PlanService, reader)

    def counted(self: PlanService, raw: Any) -> Any:
        found = original(self, raw)
        reads.append(found is not None)
        return found

    monkeypatch.setattr(PlanService, reader, counted)
    return reads


def same_tensors(encoder: SceneEncoder, a: Any, b: Any) -> bool:
    x, y = encoder.encode([a]), encoder.encode([b])
    return all(torch.equal(getattr(x, f.name), getattr(y, f.name)) for f in fields(x))


def test_plain_items_are_the_per_item_path_s_and_nothing_it_refuses() -> None:
    service = PlanService(DOMAIN, NoModels())
    encoder = SceneEncoder(DOMAIN.vocabulary, cache_size=0)
    counts = {"plain": 0, "left to the per-item path, valid": 0, "refused": 0}
    for what, raw in varied_bodies(600, seed=3):
        plain = service.plain_item(copy.deepcopy(raw))
        slow = per_item(service, raw)
        if isinstance(slow, Exception):
            assert plain is None, f"{what}: the plain reader took what is refused: {slow}"
            counts["refused"] += 1
            continue
        if plain is None:
            counts["left to the per-item path, valid"] += 1
            continue
        counts["plain"] += 1
        (item, decoder), (slow_item, slow_decoder) = plain, slow
        assert (item.task, decoder) == (slow_item.task, slow_decoder), what
        assert item.scene == encoder.rows(slow_item.scene), what
        assert same_tensors(encoder, item.scene, slow_item.scene), what
    # Each kind is well represented: the comparison is not vacuous.
    assert counts["plain"] >= 150 and counts["refused"] >= 150, counts
    assert counts["left to the per-item path, valid"] >= 10, counts


def test_a_batch_answers_the_same_with_the_plain_path_or_without(tmp_path, monkeypatch) -> None:
    settings = make_settings(tmp_path, plan_batch_limit=400)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    varied = varied_bodies(300, seed=5)
    # NaN and infinity are not JSON: orjson refuses the body, which then goes through
    # FastAPI's handler (the second batch); the first holds everything else.
    finite = [body for what, body in varied if "nan" not in what and "inf" not in what]
    # orjson reads a 30-digit integer as a float, json as an int: the same error all the same.
    huge = plain_bodies(1, seed=6)[0]
    huge["scene"]["objects"][0]["bbox"][0] = 123456789012345678901234567890
    finite.insert(40, huge)
    not_json = next(body for what, body in varied if "nan" in what)
    batches = [finite, [body for _, body in varied[:59]] + [not_json]]
    answers: dict[str, list[bytes]] = {}
    plain_used: list[bool] = []

    # The per-item path: a content type with a charset takes FastAPI's handler (json's parse).
    content_types = {"plain": "application/json", "per item": "application/json; charset=utf-8"}
    for mode, content_type in content_types.items():
        if mode == "plain":
            plain_used = counted_reads(monkeypatch, "plain_item")
        else:
            monkeypatch.setattr(PlanService, "plain_item", lambda self, raw: None)
        with api_client(settings, "plan") as client:
            answers[mode] = []
            for batch in batches:
                response = client.post(
                    "/plan/batch",
                    content=json.dumps({"requests": batch}),
                    headers={"content-type": content_type},
                )
                assert response.status_code == 200, response.text[:500]
                answers[mode].append(response.content)
    assert sum(plain_used) >= 80  # the plain path answered a good share
    assert answers["plain"] == answers["per item"]
    results = json.loads(answers["plain"][0])["results"]
    assert sum("error" in r for r in results) >= 100
    assert sum("plan" in r for r in results) >= 80
    assert "bbox" in results[40]["error"]["message"]


def test_plain_scenes_encode_in_a_batch_as_their_scenes() -> None:
    service = PlanService(DOMAIN, NoModels())
    encoder = SceneEncoder(DOMAIN.vocabulary, cache_size=0)
    bodies = plain_bodies(20, seed=9)
    rows = [service.plain_item(b)[0].scene for b in bodies]
    scenes = [per_item(service, b)[0].scene for b in bodies]
    mixed = [
        row if i % 2 else scene for i, (row, scene) in enumerate(zip(rows, scenes, strict=True))
    ]
    whole_rows, whole_scenes = encoder.encode(rows), encoder.encode(scenes)
    whole_mixed = encoder.encode(mixed)
    for f in fields(whole_rows):
        assert torch.equal(getattr(whole_rows, f.name), getattr(whole_scenes, f.name))
        assert torch.equal(getattr(whole_mixed, f.name), getattr(whole_scenes, f.name))


def typed(raw: Any) -> Any:
    """`raw` as the typed decoder reads it in a batch of one; None where the body is not of
    the plain shape (then the route parses it as ever)."""
    requests = decode_batch(json.dumps({"requests": [raw]}).encode())
    return None if requests is None else requests[0]


def test_typed_items_are_the_per_item_path_s_and_nothing_it_refuses() -> None:
    service = PlanService(DOMAIN, NoModels())
    encoder = SceneEncoder(DOMAIN.vocabulary, cache_size=0)
    counts = {"typed": 0, "typed, not plain": 0, "not the shape": 0, "refused": 0}
    for what, raw in varied_bodies(600, seed=3):
        request = typed(copy.deepcopy(raw))
        slow = per_item(service, raw)
        plain = service.plain_item(copy.deepcopy(raw))
        if request is None:
            assert plain is None, f"{what}: plain, yet not of the typed shape"
            counts["not the shape"] += 1
            continue
        item = service.typed_item(request)
        if isinstance(slow, Exception):
            assert item is None, f"{what}: the typed reader took what is refused: {slow}"
            counts["refused"] += 1
            continue
        # Every plain item is a typed one; the typed reader reads integers as floats too.
        assert item is not None or plain is None, what
        if item is None:
            continue
        counts["typed"] += 1
        counts["typed, not plain"] += plain is None
        (typed_item, decoder), (slow_item, slow_decoder) = item, slow
        assert (typed_item.task, decoder) == (slow_item.task, slow_decoder), what
        assert typed_item.scene == encoder.rows(slow_item.scene), what
        assert same_tensors(encoder, typed_item.scene, slow_item.scene), what
        if plain is not None:
            assert typed_item == plain[0], what
    assert counts["typed"] >= 150 and counts["refused"] >= 60, counts
    assert counts["not the shape"] >= 100 and counts["typed, not plain"] >= 5, counts


def test_a_typed_batch_answers_as_each_item_alone_would(tmp_path, monkeypatch) -> None:
    """A body of the plain shape from the first item to the last, some of its items invalid
    by value (an unknown class, a box outside the image, a 30-digit number, an unknown task):
    answered through the typed decoder, byte for byte as FastAPI's handler and the per-item
    path answer it."""
    settings = make_settings(tmp_path, plan_batch_limit=400)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    batch = [body for _, body in varied_bodies(400, seed=8) if typed(body) is not None]
    huge = plain_bodies(1, seed=6)[0]  # json reads it as an int, orjson and msgspec as a float
    huge["scene"]["objects"][0]["bbox"][0] = 123456789012345678901234567890
    batch.insert(30, huge)
    assert typed(huge) is not None
    typed_calls: list[bool] = []
    answers = {}
    # The per-item path: a content type with a charset takes FastAPI's handler (json's parse),
    # and no item is read plainly.
    for mode in ("typed", "per item"):
        if mode == "typed":
            typed_calls = counted_reads(monkeypatch, "typed_item")
            content_type = "application/json"
        else:
            monkeypatch.setattr(PlanService, "plain_item", lambda self, raw: None)
            content_type = "application/json; charset=utf-8"
        with api_client(settings, "plan") as client:
            response = client.post(
                "/plan/batch",
                content=json.dumps({"requests": batch}),
                headers={"content-type": content_type},
            )
        assert response.status_code == 200, response.text[:500]
        answers[mode] = response.content
    assert len(typed_calls) == len(batch)  # the typed body was read typed, each item once
    assert answers["typed"] == answers["per item"]
    results = json.loads(answers["typed"])["results"]
    assert sum("error" in r for r in results) >= 40
    assert sum("plan" in r for r in results) >= 80
    assert sum(typed_calls) == sum("plan" in r for r in results)
    assert "bbox" in results[30]["error"]["message"]


def test_repeated_keys_read_the_last_value_in_every_path(tmp_path, monkeypatch) -> None:
    """JSON with a key twice (the last value counts, in json, orjson and msgspec alike):
    the typed decoder's answer is FastAPI's handler's, byte for byte."""
    settings = make_settings(tmp_path)
    prepare_database(settings)
    register_model(settings, "aog_lstm")
    good, other = (json.dumps(body) for body in plain_bodies(2, seed=11))
    inner = good[1:-1]
    twice = good.replace('"class": ', '"class": "mug", "attributes": {"x": "y"}, "class": ', 1)
    bodies = [
        # a second `requests`: the first one's item is not planned
        f'{{"requests": [{other}], "requests": [{good}, {good}]}}',
        # an object's `class` twice, the first unknown; its attributes twice, the first bad
        f'{{"requests": [{twice}]}}',
        # the task twice, the last unknown
        f'{{"requests": [{{{inner}, "task": "fly"}}, {good}]}}',
    ]
    answers: dict[str, list[bytes]] = {"typed": [], "per item": []}
    for mode in answers:
        if mode == "per item":
            monkeypatch.setattr(PlanService, "plain_item", lambda self, raw: None)
        content_type = "application/json" + ("; charset=utf-8" if mode == "per item" else "")
        with api_client(settings, "plan") as client:
            for body in bodies:
                response = client.post(
                    "/plan/batch", content=body, headers={"content-type": content_type}
                )
                assert response.status_code == 200, response.text[:500]
                answers[mode].append(response.content)
    assert answers["typed"] == answers["per item"]
    first, second, third = (json.loads(a)["results"] for a in answers["typed"])
    assert len(first) == 2 and all("plan" in r for r in first)
    # The object's last attributes are its own, unless it had none: then the bad ones stay.
    kept = json.loads(bodies[1])["requests"][0]["scene"]["objects"][0].get("attributes")
    assert ("error" in second[0]) == (kept == {"x": "y"})
    assert "error" in third[0] and "plan" in third[1]
    assert all(typed_body is not None for typed_body in map(_typed_body, bodies))


def _typed_body(body: str) -> Any:
    return decode_batch(body.encode())


def test_the_remembered_attribute_settings_are_bounded_and_change_no_rows(monkeypatch) -> None:
    from ml.encode import scene_json

    bodies = [raw for _, raw in varied_bodies(300, seed=4)]
    unbounded = scene_json.SceneReader(SceneEncoder(DOMAIN.vocabulary, cache_size=0))
    expected = [unbounded.rows(copy.deepcopy(raw.get("scene"))) for raw in bodies]
    monkeypatch.setattr(scene_json, "_KNOWN_LIMIT", 3)
    bounded = scene_json.SceneReader(SceneEncoder(DOMAIN.vocabulary, cache_size=0))
    for _ in range(2):  # read twice: the second time from what the first remembered
        assert [bounded.rows(copy.deepcopy(raw.get("scene"))) for raw in bodies] == expected
    assert len(bounded._known) == 3 < len(unbounded._known)
    assert sum(rows is not None for rows in expected) >= 100
