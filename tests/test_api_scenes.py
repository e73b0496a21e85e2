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
