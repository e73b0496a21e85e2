"""Every route of the app, for every role, both key scopes and anonymous, against the one
permission matrix (app.security.permissions), which SECURITY.md must list as it is.

Routes come from the app itself, so a route added tomorrow is walked too; one without a
permission check (and not in the short list of public paths) fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from api_helpers import make_settings, prepare_database
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient
from security_helpers import ROLES, add_key, add_user, session_cookie

from app.main import create_app
from app.security.permissions import (
    PERMISSIONS,
    PUBLIC_PATHS,
    ROLE_PERMISSIONS,
    SCOPE_PERMISSIONS,
)

ROOT = Path(__file__).resolve().parent.parent
CALLERS = ("anonymous", *(f"role:{r}" for r in ROLES), "key:plan", "key:api")


def declared(dependant) -> list[tuple[str, str]]:
    """(kind, value) of every permission/scope check among a route's dependencies."""
    found = []
    call = dependant.call
    for attribute in ("permission", "scope"):
        if call is not None and hasattr(call, attribute):
            found.append((attribute, getattr(call, attribute)))
    for sub in dependant.dependencies:
        found.extend(declared(sub))
    return found


def all_routes(app) -> list[tuple[str, str, list[tuple[str, str]], bool]]:
    """(method, path, checks, is_page) for every HTTP route of the app, included routers too."""
    routes = []
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if not isinstance(route, APIRoute):
            continue
        for method in sorted(context.methods or ()):
            if method == "HEAD":
                continue
            page = not route.include_in_schema
            routes.append((method, context.path, declared(context.dependant), page))
    return routes


def concrete(path: str) -> str:
    # Ids that do not exist: the check runs before the handler looks anything up, and no
    # allowed call can change a real row (no key is revoked, no user disabled by the walk).
    return re.sub(r"\{[^}]+\}", "999999", path)


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    settings = make_settings(tmp_path_factory.mktemp("perm"))
    prepare_database(settings)
    for role in ROLES:
        add_user(settings, f"the-{role}", role)
    keys = {scope: add_key(settings, scope) for scope in SCOPE_PERMISSIONS}
    app = create_app(settings)
    with TestClient(app, raise_server_exceptions=False, follow_redirects=False) as client:
        yield settings, app, client, keys


def headers_for(caller: str, settings, keys) -> dict[str, str]:
    kind, _, name = caller.partition(":")
    if kind == "role":
        cookie, csrf = session_cookie(settings, f"the-{name}")
        return {"Cookie": f"aogplan_session={cookie}", "X-CSRF-Token": csrf}
    if kind == "key":
        return {"Authorization": f"Bearer {keys[name]}"}
    return {}


def granted(caller: str) -> frozenset[str]:
    kind, _, name = caller.partition(":")
    if kind == "role":
        return ROLE_PERMISSIONS[name]
    if kind == "key":
        return SCOPE_PERMISSIONS[name]
    return frozenset()


def test_every_route_is_public_by_name_or_checks_exactly_one_permission(walk) -> None:
    _, app, _, _ = walk
    routes = all_routes(app)
    assert len(routes) > 40, "the walk found too few routes: is it reading the router?"
    unchecked = [
        (method, path)
        for method, path, checks, _ in routes
        if not checks and path not in PUBLIC_PATHS
    ]
    assert unchecked == [], f"routes with no require()/require_scope(): {unchecked}"
    for method, path, checks, _ in routes:
        assert len(set(checks)) <= 1, f"{method} {path} declares several checks: {checks}"
        for _, value in checks:
            assert value in PERMISSIONS, f"{method} {path} needs unknown permission {value!r}"


@pytest.mark.parametrize("caller", CALLERS)
def test_every_route_answers_per_the_matrix(walk, caller) -> None:
    settings, app, client, keys = walk
    wrong = []
    for method, path, checks, page in all_routes(app):
        if not checks:
            continue
        (_, needed), *_ = checks
        headers = headers_for(caller, settings, keys)
        body = {} if method in ("POST", "PUT", "PATCH") else None
        response = client.request(method, concrete(path), json=body, headers=headers)
        status = response.status_code
        if needed in granted(caller):
            location = response.headers.get("location", "")
            ok = status not in (401, 403) and not location.startswith("/login?next=")
        elif caller == "anonymous":
            if page and method == "GET":
                ok = status == 303 and response.headers["location"].startswith("/login?next=")
            else:
                ok = status == 401
        elif page and method == "GET":
            ok = status == 403 and "Not allowed" in response.text  # an HTML page, not JSON
        else:
            ok = status == 403 and response.json()["error"]["code"] == "forbidden"
        if not ok:
            wrong.append(f"{method} {path} (needs {needed}): {status} {response.text[:120]}")
    assert wrong == [], f"{caller}:\n" + "\n".join(wrong)


def test_public_paths_answer_without_signing_in(walk) -> None:
    _, _, client, _ = walk
    for path in ("/healthz", "/login", "/openapi.json", "/docs", "/static/app.css"):
        response = client.get(path)
        assert response.status_code == 200, (path, response.status_code)
    assert client.get("/readyz").status_code in (200, 503)  # no models: 503, but not 401


def test_plan_is_open_only_when_the_setting_says_so(tmp_path) -> None:
    settings = make_settings(tmp_path)
    assert settings.plan_requires_key is True  # the default outside the demo
    demo = settings.model_copy(update={"plan_requires_key": False})
    with TestClient(create_app(demo), raise_server_exceptions=False) as client:
        assert client.post("/plan", json={}).status_code == 422  # validated, not refused
        assert client.get("/api/scenes").status_code == 401  # the rest stays closed
    with TestClient(create_app(settings), raise_server_exceptions=False) as client:
        assert client.post("/plan", json={}).status_code == 401


def _doc_matrix() -> dict[str, set[str]]:
    """The permission table of SECURITY.md: {"role admin": {...}, "key plan": {...}}."""
    text = (ROOT / "SECURITY.md").read_text()
    header = None
    rows: dict[str, set[str]] = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells and cells[0] == "caller" and len(cells) > 1:
            header = cells[1:]
            continue
        match = re.fullmatch(r"(role|key scope) `([a-z]+)`", cells[0]) if cells else None
        if header and match:
            kind = "role" if match.group(1) == "role" else "key"
            rows[f"{kind} {match.group(2)}"] = {
                perm for perm, cell in zip(header, cells[1:], strict=True) if cell == "yes"
            }
            assert all(c in ("yes", "no") for c in cells[1:]), line
    assert header == list(PERMISSIONS), f"SECURITY.md's table columns: {header}"
    return rows


def test_security_md_lists_exactly_the_matrix() -> None:
    expected = {f"role {r}": set(p) for r, p in ROLE_PERMISSIONS.items()}
    expected |= {f"key {s}": set(p) for s, p in SCOPE_PERMISSIONS.items()}
    assert _doc_matrix() == expected
    text = (ROOT / "SECURITY.md").read_text()
    for path in PUBLIC_PATHS:
        assert f"`{path}`" in text, f"SECURITY.md does not list the public path {path}"
