"""The browser pages render for an empty database and for a small seeded one, escape user
data, embed their script data as JSON that cannot close its tag, and carry no inline script.

Browser behaviour (drawing, labeling, review, jobs) is in tests/browser/; these are the fast
server-side checks of every page.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from html.parser import HTMLParser
from pathlib import Path

import pytest
from api_helpers import make_settings, prepare_database, register_model
from browser.ui_helpers import add_generated_samples, add_scene, seed_small, session_cookie
from fastapi.testclient import TestClient
from markupsafe import escape

from app.main import create_app

HOSTILE = '</script><script>alert(1)</script><img src=x onerror="alert(2)">'
PAGES = ["/", "/scenes", "/review", "/jobs", "/models", "/tasks", "/tasks/make_tea", "/plan"]
# What each page must show, found by id or a distinctive piece of markup.
KEY_ELEMENTS = {
    "/": ['id="tasks-h"', "What to do next"],
    "/scenes": ['id="upload-panel"', 'id="upload-files"', 'name="split"'],
    "/review": ['id="queue"', 'id="accept"', 'id="correct"', 'id="reject"', 'data-count="pending"'],
    "/jobs": ['id="start-pipeline"', 'id="job-kind"', 'id="job-progress"', 'id="job-log"'],
    "/models": ["AOG-LSTM", "Action-LSTM"],
    "/tasks": ['class="task-grid"'],
    "/tasks/make_tea": ['id="aog"', "or-node-list", "EmptyCup"],
    "/plan": ['id="plan-form"', 'id="plan-task"', 'id="plan-decoder"', 'id="stage"'],
}


def client_for(tmp_path: Path, seed: bool) -> Iterator[tuple[TestClient, dict]]:
    settings = make_settings(tmp_path / "var")
    prepare_database(settings)
    ids: dict = {}
    if seed:
        seed_small(settings)
        ids["scene"] = add_scene(settings, task="make_tea", seed=3, name=HOSTILE)
        ids["pool"] = [add_scene(settings, task="make_tea", seed=s, split="pool") for s in (4, 5)]
        ids["samples"] = add_generated_samples(settings, ids["pool"], "make_tea")
        # An active AOG-LSTM (tiny, untrained): the or-node page asks it for a suggestion.
        ids["fresh"] = add_scene(settings, task="make_tea", seed=6)
        register_model(settings, "aog_lstm")
    cookie = session_cookie(settings, "pages-admin", "admin")
    with TestClient(create_app(settings)) as client:
        client.cookies.set(cookie["name"], cookie["value"])
        yield client, ids


@pytest.fixture(scope="module")
def empty(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    for client, _ in client_for(tmp_path_factory.mktemp("pages-empty"), seed=False):
        yield client


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestClient, dict]]:
    yield from client_for(tmp_path_factory.mktemp("pages-seeded"), seed=True)


def page_data(text: str) -> dict:
    match = re.search(r'<script type="application/json" id="page-data">(.*?)</script>', text, re.S)
    assert match, "the page embeds no page data"
    return json.loads(match.group(1))


class _Tags(HTMLParser):
    """Every start tag with its attributes, as a browser's parser reads them."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []
        self.script_bodies: list[tuple[dict, str]] = []
        self._in_script: dict | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self.tags.append((tag, dict(attrs)))
        if tag == "script":
            self._in_script = dict(attrs)

    def handle_data(self, data: str) -> None:
        if self._in_script is not None:
            self.script_bodies.append((self._in_script, data))

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in_script = None


def assert_no_inline_script(text: str) -> None:
    parsed = _Tags()
    parsed.feed(text)
    for tag, attrs in parsed.tags:
        handlers = [a for a in attrs if a.startswith("on")]
        assert not handlers, f"<{tag}> has event-handler attributes {handlers}"
        if tag == "script":
            assert "src" in attrs or attrs.get("type") == "application/json", attrs
    for attrs, body in parsed.script_bodies:
        assert attrs.get("type") == "application/json", f"inline script: {body[:80]}"
        json.loads(body)  # data only: the whole body is one JSON value


@pytest.mark.parametrize("path", PAGES)
def test_every_page_renders_on_an_empty_database(empty: TestClient, path: str) -> None:
    response = empty.get(path)
    assert response.status_code == 200, response.text[:500]
    assert response.headers["content-type"].startswith("text/html")
    text = response.text
    for needle in KEY_ELEMENTS[path]:
        assert needle in text, f"{path} lacks {needle!r}"
    assert '<meta name="csrf-token" content="' in text
    assert 'aria-current="page"' in text
    assert_no_inline_script(text)
    assert page_data(text)["user"] == "pages-admin"


def test_the_empty_dashboard_says_what_to_do_first(empty: TestClient) -> None:
    text = empty.get("/").text
    assert "There are no scenes yet" in text
    assert "No active model for the AOG-LSTM" in text
    assert text.count('<tr data-task="') == 15  # the household domain's tasks, still 0 data


def test_unknown_scene_and_task_are_a_readable_404(empty: TestClient) -> None:
    for path in ("/scenes/999", "/scenes/999/tasks/make_tea", "/tasks/no_such_task"):
        response = empty.get(path)
        assert response.status_code == 404
        assert "Not found" in response.text
    response = empty.get("/tasks/no_such_task")
    assert "task &#39;no_such_task&#39;" in response.text


@pytest.mark.parametrize("path", PAGES)
def test_every_page_renders_on_a_seeded_database(seeded, path: str) -> None:  # type: ignore[no-untyped-def]
    client, _ = seeded
    response = client.get(path)
    assert response.status_code == 200, response.text[:500]
    for needle in KEY_ELEMENTS[path]:
        assert needle in response.text
    assert_no_inline_script(response.text)


def test_seeded_dashboard_counts(seeded) -> None:  # type: ignore[no-untyped-def]
    client, _ = seeded
    text = client.get("/").text
    row = re.search(r'<tr data-task="make_tea">(.*?)</tr>', text, re.S).group(1)
    cells = re.findall(r'<td class="num[^"]*">(\d+)</td>', row)
    # task 2: annotated (train) 2, held out (val) 1, generated 2, pending 2, reviewed 0 0 0
    assert cells[:8] == ["2", "2", "1", "2", "2", "0", "0", "0"]
    assert "wait for review" in text


def test_scene_pages_embed_the_scene_and_escape_its_name(seeded) -> None:  # type: ignore[no-untyped-def]
    client, ids = seeded
    scene_id = ids["scene"]
    api = client.get(f"/api/scenes/{scene_id}").json()
    for path in (
        f"/scenes/{scene_id}",
        f"/scenes/{scene_id}/tasks/make_tea",
        "/scenes?task=make_tea",
        f"/plan?scene={scene_id}",
    ):
        text = client.get(path).text
        assert HOSTILE not in text, path
        assert "<script>alert(1)" not in text
        assert_no_inline_script(text)
    text = client.get(f"/scenes/{scene_id}").text
    assert str(escape(HOSTILE)) in text  # shown as text, the way Jinja escapes it
    data = page_data(text)
    # The JSON survives intact for the scripts: same objects and version as the API's.
    assert data["scene"]["name"] == HOSTILE
    assert data["scene"]["objects"] == api["objects"]
    assert data["scene"]["version"] == api["version"]
    assert data["scene"]["image_url"] == api["image_url"]
    assert "pot" in data["classes"] and data["class_attrs"]["pot"]["temperature"] == ["cold", "hot"]


def test_or_node_page_embeds_the_task_and_the_model_suggestion(seeded) -> None:  # type: ignore[no-untyped-def]
    client, ids = seeded
    pool_scene, sample = ids["pool"][0], ids["samples"][0]
    data = page_data(client.get(f"/scenes/{pool_scene}/tasks/make_tea?sample={sample}").text)
    assert data["task"]["name"] == "make_tea"
    assert [n["type"] for n in data["task"]["aog"]["nodes"]].count("or") == 10
    assert data["correcting"] is True
    suggestion = data["suggestion"]
    assert suggestion["sample_id"] == sample
    assert len(suggestion["distributions"]) == len(suggestion["choices"])
    # A scene of this task without an annotation to go on to after saving.
    assert isinstance(data["next_scene_id"], int)


def test_or_node_page_asks_the_active_model_when_no_sample_exists(seeded) -> None:  # type: ignore[no-untyped-def]
    from ml.household import load_household

    client, ids = seeded
    data = page_data(client.get(f"/scenes/{ids['fresh']}/tasks/make_tea").text)
    suggestion = data["suggestion"]
    assert suggestion["model"] == {"kind": "aog_lstm", "version": 1}
    assert suggestion["sample_id"] is None and data["correcting"] is False
    aog = load_household().task("make_tea").aog
    walk = aog.walk(suggestion["choices"])
    assert walk.complete  # a whole parse, one distribution per or-node it visits
    assert len(suggestion["distributions"]) == len(suggestion["choices"])
    for dist in suggestion["distributions"]:
        assert len(dist) == 2 and abs(sum(dist) - 1) < 1e-4


def test_review_page_orders_by_uncertainty_and_filters(seeded) -> None:  # type: ignore[no-untyped-def]
    client, _ = seeded
    data = page_data(client.get("/review?task=make_tea").text)
    values = [q["uncertainty"] for q in data["queue"]]
    assert len(values) == 2 and values == sorted(values, reverse=True)
    assert set(data["scenes"]) == {str(q["scene_id"]) for q in data["queue"]}
    low = min(values)
    data = page_data(client.get(f"/review?task=make_tea&max_uncertainty={low}").text)
    assert [q["uncertainty"] for q in data["queue"]] == [low]
    assert data["matching"] == 1


def test_bad_filters_are_named_not_a_server_error(seeded) -> None:  # type: ignore[no-untyped-def]
    client, _ = seeded
    text = client.get("/scenes?split=holdout&task=fly&annotated=maybe").text
    assert "unknown split &#39;holdout&#39;; allowed: train, val, test, test_unseen, pool" in text
    assert "unknown task &#39;fly&#39;" in text
    assert "annotated must be yes or no" in text
    text = client.get("/review?state=lost&min_uncertainty=0.6&max_uncertainty=0.1").text
    assert "unknown review state &#39;lost&#39;" in text
    assert "both ignored" in text
    assert client.get("/review?min_uncertainty=nan").status_code == 422


def test_scenes_list_filters_and_paginates(seeded) -> None:  # type: ignore[no-untyped-def]
    client, _ = seeded
    text = client.get("/scenes?split=pool").text
    cards = re.findall(r'<li class="scene-card" data-scene="(\d+)"', text)
    assert cards and all('badge-split">pool<' in text for _ in cards)
    assert 'badge-split">train<' not in text
    unannotated = client.get("/scenes?task=make_tea&annotated=no").text
    assert "Label or-nodes" in unannotated


def test_pages_need_a_signed_in_person(tmp_path: Path) -> None:
    settings = make_settings(tmp_path / "var")
    prepare_database(settings)
    with TestClient(create_app(settings)) as anonymous:
        response = anonymous.get("/scenes", follow_redirects=False)
        assert response.status_code in (302, 303)
        assert response.headers["location"].startswith("/login")
        assert anonymous.get("/static/api.js").status_code == 200


def test_static_files_are_served_with_their_types(empty: TestClient) -> None:
    js = empty.get("/static/api.js")
    assert js.status_code == 200 and "javascript" in js.headers["content-type"]
    assert "X-CSRF-Token" in js.text
    assert "text/css" in empty.get("/static/app.css").headers["content-type"]
    assert empty.get("/static/../app/main.py").status_code == 404
