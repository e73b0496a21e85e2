"""Script injection through what people type: scene names, file names, annotation comments,
key names. Every page is rendered with them stored and must show them escaped; the only
scripts on a page are our static files and inert JSON; the CSP forbids inline scripts."""

from __future__ import annotations

import io
import re
from html.parser import HTMLParser

import pytest
from api_helpers import make_settings, prepare_database
from factories import oracle_scene
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient
from PIL import Image
from security_helpers import add_key, add_user, sign_in

from app.db import get_database
from app.main import create_app
from app.storage.domain import current_domain

CLOSE_SCRIPT = "</script><script>alert(1)</script>"
IMG_ONERROR = "<img src=x onerror=alert(1)>"
ATTR_BREAK = '"><svg onload=alert(1)>'
PAYLOADS = (CLOSE_SCRIPT, IMG_ONERROR, ATTR_BREAK)


def png() -> bytes:
    out = io.BytesIO()
    Image.new("RGB", (64, 48), (50, 50, 50)).save(out, format="PNG")
    return out.getvalue()


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """A service whose scenes, files, annotations and keys are named with the payloads."""
    settings = make_settings(tmp_path_factory.mktemp("xss"))
    prepare_database(settings)
    add_user(settings, "root", "admin")
    key = {"Authorization": f"Bearer {add_key(settings, 'api')}"}
    app = create_app(settings)
    with TestClient(app, raise_server_exceptions=False) as client:
        with get_database(settings).transaction(readonly=True) as session:
            domain = current_domain(session)
        scene_ml, label = oracle_scene(domain, "pour_water", seed=3)
        scene, choices = scene_ml.to_dict(), list(label.choices)
        ids = []
        for payload in PAYLOADS:
            made = client.post(
                "/api/scenes", json={**scene, "name": payload, "split": "train"}, headers=key
            )
            assert made.status_code == 201, made.text
            ids.append(made.json()["id"])
            note = client.post(
                "/api/annotations",
                json={
                    "scene_id": made.json()["id"],
                    "task": "pour_water",
                    "choices": choices,
                    "comment": payload,
                    "annotator": payload,
                },
                headers=key,
            )
            assert note.status_code == 201, note.text
        # File names: a name with "/" is refused outright, so only the others are stored.
        for payload in (IMG_ONERROR, ATTR_BREAK):
            upload = client.post(
                "/api/scenes/upload",
                files={"image": (f"{payload}.png", png(), "image/png")},
                headers=key,
            )
            assert upload.status_code == 201, upload.text
            # (httpx writes a quote in a multipart file name as %22; the rest arrives as is)
            assert payload.lstrip('"') in upload.json()["name"]
            ids.append(upload.json()["id"])
        csrf = sign_in(client, "root")
        for payload in PAYLOADS:
            made = client.post("/api/keys", json={"scope": "plan", "name": payload[:100]})
            assert made.status_code == 201, made.text
        yield app, client, ids, csrf


def page_paths(app, scene_id: int) -> list[str]:
    paths = []
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute) and not route.include_in_schema and "GET" in context.methods:
            path = context.path.replace("{scene_id}", str(scene_id))
            paths.append(path.replace("{task_name}", "pour_water"))
    return paths


SCRIPT_TAG = re.compile(r"<script\b([^>]*)>", re.I)


class _Elements(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.handlers: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        # The pages use no inline handlers at all (CSP would block them): any is injected.
        self.handlers += [f"<{tag} {name}=...>" for name, _ in attrs if name.startswith("on")]


def event_handlers(html: str) -> list[str]:
    parser = _Elements()
    parser.feed(html)
    return parser.handlers


def test_every_page_shows_the_payloads_escaped(stored) -> None:
    app, client, ids, _ = stored
    rendered = ""
    for scene_id in ids:
        for path in page_paths(app, scene_id):
            for query in ("", "?split=train"):
                response = client.get(path + query)
                assert response.status_code in (200, 404), (path, response.status_code)
                if "text/html" not in response.headers.get("content-type", ""):
                    continue
                body = response.text
                for payload in PAYLOADS:
                    assert payload not in body, f"{path}: {payload!r} unescaped"
                handlers = event_handlers(body)
                assert handlers == [], f"{path}: elements with event handlers: {handlers}"
                for attributes in SCRIPT_TAG.findall(body):
                    inert = 'type="application/json"' in attributes
                    ours = re.search(r'src="/static/[^"]+"', attributes)
                    assert inert or ours, f"{path}: unexpected <script{attributes}>"
                rendered += body
    # They were on the pages, escaped (as HTML text, or inside JSON for the page scripts).
    assert "&lt;img src=x onerror=alert(1)&gt;" in rendered
    assert "\\u003c/script\\u003e\\u003cscript\\u003ealert(1)" in rendered
    assert "&#34;&gt;&lt;svg onload=alert(1)&gt;" in rendered or "&quot;&gt;&lt;svg" in rendered


def test_pages_embed_data_as_json_that_cannot_close_the_script_tag(stored) -> None:
    _, client, ids, _ = stored
    body = client.get(f"/scenes/{ids[0]}").text
    data = re.search(r'<script type="application/json" id="page-data">(.*?)</script>', body, re.S)
    assert data, "the labeling page embeds its data"
    assert "</" not in data.group(1) and "<" not in data.group(1)
    import json

    assert json.loads(data.group(1))["scene"]["name"] == CLOSE_SCRIPT


def test_every_page_sends_the_security_headers(stored) -> None:
    app, client, ids, _ = stored
    for path in page_paths(app, ids[0]):
        response = client.get(path)
        csp = response.headers["content-security-policy"]
        directives = dict(d.strip().split(" ", 1) for d in csp.split(";"))
        assert directives["script-src"] == "'self'", path
        assert "unsafe-inline" not in directives["script-src"]
        assert "unsafe-eval" not in csp
        assert directives["frame-ancestors"] == "'none'" and directives["object-src"] == "'none'"
        assert response.headers["x-content-type-options"] == "nosniff"
        assert response.headers["x-frame-options"] == "DENY"
        assert response.headers["referrer-policy"] == "same-origin"
    # JSON and images carry nosniff too.
    assert client.get("/api/scenes").headers["x-content-type-options"] == "nosniff"


def test_the_templates_never_mark_data_safe() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent / "templates"
    offenders = [
        f"{path.name}:{n}"
        for path in sorted(root.glob("*.html"))
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if re.search(r"\|\s*safe\b|autoescape\s+false|Markup\(", line)
    ]
    assert offenders == []


def test_hostile_query_parameters_on_every_page(stored) -> None:
    """Filters a page does not know, or values it does not allow: a 4xx or the page, never a
    500, and whatever is reflected comes back escaped."""
    app, client, ids, _ = stored
    hostile = {
        "split": IMG_ONERROR,
        "task": CLOSE_SCRIPT,
        "state": "pending' OR 1=1 --",
        "page": "-1",
        "sort": "password_hash",
        "min_uncertainty": "nan",
        "next": "//evil.example/",
    }
    for path in page_paths(app, ids[0]):
        response = client.get(path, params=hostile)
        assert response.status_code < 500, (path, response.status_code, response.text[:200])
        for payload in PAYLOADS:
            assert payload not in response.text, path
    login_page = client.get("/login", params={"next": CLOSE_SCRIPT})
    assert CLOSE_SCRIPT not in login_page.text
