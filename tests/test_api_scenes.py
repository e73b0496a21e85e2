"""/api/scenes: create (JSON, image upload), list with filters and pages, get, edit with an
optimistic version (409 with what changed), delete."""

from __future__ import annotations

import io
import json

import pytest
from api_helpers import CUP_AND_POT, api_client, api_key, make_settings
from PIL import Image

CUP = CUP_AND_POT["objects"][0]
POT = CUP_AND_POT["objects"][1]


@pytest.fixture
def client(tmp_path):
    with api_client(make_settings(tmp_path)) as client:
        yield client


def png_bytes(size=(64, 48), color=(200, 30, 30)) -> bytes:
    out = io.BytesIO()
    Image.new("RGB", size, color).save(out, format="PNG")
    return out.getvalue()


def create(client, **body):
    response = client.post("/api/scenes", json={"objects": [CUP], **body})
    assert response.status_code == 201, response.text
    return response.json()


def test_create_then_get_fills_attribute_defaults(client) -> None:
    scene = create(client, name="kitchen", objects=[POT], split="train", task="pour_water")
    assert scene["version"] == 1 and scene["split"] == "train" and scene["task"] == "pour_water"
    got = client.get(f"/api/scenes/{scene['id']}").json()
    defaults = {"content": "empty", "temperature": "cold"}
    assert got["objects"] == [{"class": "pot", "bbox": POT["bbox"], "attributes": defaults}]
    assert got["agent"] == {"x": 0.5, "y": 1.0}


def test_invalid_objects_name_the_field_and_allowed_values(client) -> None:
    response = client.post(
        "/api/scenes", json={"objects": [{**CUP, "attributes": {"content": "juice"}}]}
    )
    assert response.status_code == 422
    field = response.json()["error"]["fields"][0]
    assert field["loc"] == ["body", "objects", 0, "attributes", "content"]
    assert field["allowed"] == ["empty", "water"]
    response = client.post("/api/scenes", json={"objects": [CUP], "split": "holdout"})
    assert response.status_code == 422
    assert "pool" in response.json()["error"]["fields"][0]["allowed"]


def test_list_filters_sorts_and_pages(client) -> None:
    for i in range(5):
        create(client, name=f"s{i}", split="train" if i % 2 else "pool")
    page = client.get("/api/scenes", params={"split": "pool", "limit": 2}).json()
    assert page["count"] == 3 and len(page["data"]) == 2
    assert all(s["split"] == "pool" for s in page["data"])
    rest = client.get("/api/scenes", params={"split": "pool", "limit": 2, "offset": 2}).json()
    assert len(rest["data"]) == 1
    assert {s["id"] for s in page["data"]}.isdisjoint({s["id"] for s in rest["data"]})
    newest = client.get("/api/scenes", params={"sort": "-id", "limit": 1}).json()["data"][0]
    assert newest["name"] == "s4"
    assert client.get("/api/scenes", params={"annotated": "true"}).json()["count"] == 0


@pytest.mark.parametrize(
    ("params", "field", "allowed"),
    [
        ({"sort": "password_hash"}, "sort", "-created_at"),
        ({"split": "secret"}, "split", "pool"),
        ({"task": "fly"}, "task", "pour_water"),
    ],
)
def test_list_parameters_are_checked_against_allow_lists(client, params, field, allowed):
    response = client.get("/api/scenes", params=params)
    assert response.status_code == 422
    error = response.json()["error"]["fields"][0]
    assert error["loc"] == ["query", field]
    assert allowed in error["allowed"]


def test_limit_is_bounded(client) -> None:
    assert client.get("/api/scenes", params={"limit": 10_000}).status_code == 422


def test_update_bumps_the_version_and_a_stale_edit_gets_409_with_what_changed(client):
    scene = create(client)
    first = client.patch(
        f"/api/scenes/{scene['id']}", json={"version": 1, "objects": [CUP, POT], "name": "a"}
    )
    assert first.status_code == 200, first.text
    assert first.json()["version"] == 2 and len(first.json()["objects"]) == 2
    stale = client.patch(f"/api/scenes/{scene['id']}", json={"version": 1, "name": "b"})
    assert stale.status_code == 409
    error = stale.json()["error"]
    assert "version 1" in error["message"] and "version 2" in error["message"]
    current = error["detail"]["current"]["scene"]
    assert current["version"] == 2 and current["name"] == "a" and len(current["objects"]) == 2
    assert client.get(f"/api/scenes/{scene['id']}").json()["name"] == "a"  # nothing overwritten


def test_two_clients_editing_one_scene(tmp_path) -> None:
    settings = make_settings(tmp_path)
    with api_client(settings) as alice:
        scene = create(alice)
        bob_headers = api_key(settings)
        seen_by_bob = alice.get(f"/api/scenes/{scene['id']}", headers=bob_headers).json()
        saved = alice.patch(
            f"/api/scenes/{scene['id']}", json={"version": scene["version"], "objects": [POT]}
        )
        assert saved.status_code == 200
        late = alice.patch(
            f"/api/scenes/{scene['id']}",
            json={"version": seen_by_bob["version"], "objects": [CUP, POT]},
            headers=bob_headers,
        )
        assert late.status_code == 409
        final = alice.get(f"/api/scenes/{scene['id']}").json()
        assert [o["class"] for o in final["objects"]] == ["pot"]


def test_unknown_scene_is_404(client) -> None:
    response = client.get("/api/scenes/999")
    assert response.status_code == 404
    assert "999" in response.json()["error"]["message"]
    assert client.patch("/api/scenes/999", json={"version": 1}).status_code == 404


def test_upload_an_image_and_get_it_back(client) -> None:
    files = {"image": ("photo.png", png_bytes(), "image/png")}
    response = client.post(
        "/api/scenes/upload",
        files=files,
        data={"split": "pool", "scene": json.dumps({"objects": [CUP]})},
    )
    assert response.status_code == 201, response.text
    scene = response.json()
    assert (scene["width"], scene["height"]) == (64, 48)
    assert scene["name"] == "photo.png" and scene["objects"][0]["class"] == "cup"
    image = client.get(scene["image_url"])
    assert image.status_code == 200
    assert image.headers["content-type"] == "image/png"
    assert image.headers["x-content-type-options"] == "nosniff"
    assert Image.open(io.BytesIO(image.content)).size == (64, 48)


@pytest.mark.parametrize(
    ("name", "content", "status"),
    [
        ("page.png", b"<html><script>alert(1)</script></html>", 415),
        ("truncated.png", png_bytes()[:40], 415),
    ],
)
def test_uploads_are_typed_by_their_bytes(client, name, content, status) -> None:
    response = client.post("/api/scenes/upload", files={"image": (name, content, "image/png")})
    assert response.status_code == status, response.text
    assert response.json()["error"]["message"]


def test_upload_with_bad_scene_json_names_the_field(client) -> None:
    response = client.post(
        "/api/scenes/upload",
        files={"image": ("a.png", png_bytes(), "image/png")},
        data={"scene": '{"objects": [{"class": "mug", "bbox": [0.1, 0.1, 0.2, 0.2]}]}'},
    )
    assert response.status_code == 422
    assert response.json()["error"]["fields"][0]["loc"][:3] == ["body", "scene", "objects"]


def test_delete_with_a_stale_version_is_refused(client) -> None:
    scene = create(client)
    assert client.delete(f"/api/scenes/{scene['id']}", params={"version": 7}).status_code == 409
    assert client.delete(f"/api/scenes/{scene['id']}", params={"version": 1}).status_code == 204
    assert client.get(f"/api/scenes/{scene['id']}").status_code == 404


@pytest.mark.parametrize(
    ("method", "url"),
    [
        ("get", "/api/scenes/9223372036854775808"),
        ("get", "/api/annotations/99999999999"),
        ("get", "/api/jobs/99999999999"),
        ("get", "/api/samples/99999999999"),
        ("get", "/api/models/action_lstm/99999999999"),
        ("delete", "/api/scenes/1?version=99999999999"),
    ],
)
def test_numbers_beyond_a_database_integer_are_422(client, method, url) -> None:
    response = getattr(client, method)(url)
    assert response.status_code == 422, response.text


# --- import / export -------------------------------------------------------------------------


def test_export_then_import_round_trips_scenes_and_annotations(tmp_path) -> None:
    with api_client(make_settings(tmp_path / "a")) as source:
        scene = create(source, name="kitchen", split="train", objects=[CUP, POT])
        saved = source.post(
            "/api/annotations", json={"scene_id": scene["id"], "task": "pour_water", "choices": [1]}
        )
        assert saved.status_code == 201
        create(source, split="pool")
        exported = source.get("/api/export.jsonl")
        assert exported.status_code == 200
        assert exported.headers["content-type"].startswith("application/x-ndjson")
        rows = [json.loads(line) for line in exported.text.splitlines()]
        train_only = source.get("/api/export.jsonl", params={"split": "train"}).text
    assert len(rows) == 2
    annotated = next(r for r in rows if r["split"] == "train")
    assert annotated["task"] == "pour_water" and annotated["choices"] == [1]
    assert annotated["plan"] == ["task_fail(task_fail)"]
    assert len(train_only.splitlines()) == 1
    bad = {**rows[1], "id": "bad-1", "scene": {"objects": [{"class": "mug", "bbox": [0, 0, 1, 1]}]}}
    upload = "\n".join(json.dumps(r) for r in [*rows, bad]) + "\n"
    with api_client(make_settings(tmp_path / "b")) as target:
        response = target.post(
            "/api/import/jsonl", files={"file": ("export.jsonl", upload, "application/x-ndjson")}
        )
        assert response.status_code == 200, response.text
        report = response.json()
        assert (report["created"], report["annotations"]) == (2, 1)
        assert report["rejected"][0]["row"] == 3 and "mug" in report["rejected"][0]["reason"]
        imported = target.get("/api/scenes", params={"split": "train"}).json()["data"][0]
        assert imported["name"] == "kitchen" and len(imported["objects"]) == 2
        again = target.post("/api/import/jsonl", files={"file": ("e.jsonl", upload)}).json()
        assert again["created"] == 0 and again["unchanged"] == 2  # re-running changes nothing


def test_import_jsonl_with_its_images(client) -> None:
    row = {
        "id": "photo-1",
        "split": "pool",
        "task": None,
        "scene": {"objects": [CUP]},
        "image": "images/photo-1.png",
        "choices": None,
        "plan": None,
        "feasible": None,
    }
    response = client.post(
        "/api/import/jsonl",
        files=[
            ("file", ("rows.jsonl", json.dumps(row) + "\n", "application/x-ndjson")),
            ("images", ("photo-1.png", png_bytes(), "image/png")),
        ],
    )
    assert response.status_code == 200, response.text
    assert response.json()["created"] == 1 and response.json()["rejected"] == []
    scene = client.get("/api/scenes").json()["data"][0]
    assert (scene["width"], scene["height"]) == (64, 48)
    assert client.get(scene["image_url"]).headers["content-type"] == "image/png"


def test_import_coco_boxes(client) -> None:
    coco = {
        "images": [{"id": 1, "file_name": "k.png", "width": 64, "height": 48}],
        "categories": [{"id": 3, "name": "cup"}, {"id": 4, "name": "spoon"}],
        "annotations": [
            {"image_id": 1, "category_id": 3, "bbox": [16, 12, 32, 24]},
            {"image_id": 1, "category_id": 4, "bbox": [0, 0, 8, 8]},
        ],
    }
    response = client.post(
        "/api/import/coco",
        files=[
            ("file", ("coco.json", json.dumps(coco), "application/json")),
            ("images", ("k.png", png_bytes(), "image/png")),
        ],
        data={"split": "pool"},
    )
    assert response.status_code == 200, response.text
    report = response.json()
    assert report["created"] == 1
    assert any("spoon" in r["reason"] for r in report["rejected"])
    scene = client.get("/api/scenes").json()["data"][0]
    assert scene["objects"][0]["bbox"] == pytest.approx([0.25, 0.25, 0.5, 0.5])


def test_import_refuses_what_is_not_its_format(client) -> None:
    not_json = client.post("/api/import/coco", files={"file": ("c.json", b"{nope")})
    assert not_json.status_code == 422 and "not JSON" in not_json.json()["error"]["message"]
    binary = client.post("/api/import/jsonl", files={"file": ("r.jsonl", b"\xff\xfe\x00")})
    assert binary.status_code == 422
    odd = client.post(
        "/api/import/jsonl",
        files=[("file", ("r.jsonl", b"")), ("images", ("a b?.png", png_bytes()))],
    )
    assert odd.status_code == 422
    assert odd.json()["error"]["fields"][0]["loc"] == ["body", "images", 0]
    # A path in the upload's name is dropped: the image lands as its bare name, where rows look.
    row = {"id": "p", "split": "pool", "scene": {"objects": []}, "image": "images/x.png"}
    climbing = client.post(
        "/api/import/jsonl",
        files=[
            ("file", ("r.jsonl", json.dumps(row) + "\n")),
            ("images", ("../../x.png", png_bytes())),
        ],
    )
    assert climbing.status_code == 200 and climbing.json()["created"] == 1, climbing.text
