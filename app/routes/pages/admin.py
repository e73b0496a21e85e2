"""The /admin page: people and API keys, with forms that post back to it (admin only).

The forms post here rather than to /api/users and /api/keys so that the page works without
scripts; each handler runs the same account functions as the JSON API and renders the page
again with what happened.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Form, Request
from fastapi.responses import HTMLResponse, Response

from app.deps import ReadSessionDep, SessionDep, require
from app.errors import ApiError
from app.routes.accounts import KeyScope, Role, UserUpdate, key_public, update_user, user_public
from app.schemas import IdPath
from app.security import accounts
from app.templating import render

router = APIRouter(include_in_schema=False, dependencies=[Depends(require("admin"))])


@router.get("/admin", response_class=HTMLResponse, include_in_schema=False)
def admin_page(request: Request, session: ReadSessionDep) -> Response:
    """People and keys: create, change roles, disable, revoke."""
    return _admin(request, session)


def _admin(
    request: Request,
    session: Any,
    *,
    new_key: str | None = None,
    message: str | None = None,
    error: str | None = None,
    status_code: int = 200,
) -> HTMLResponse:
    response = render(
        request,
        "admin.html",
        {
            "users": [user_public(u) for u in accounts.list_users(session)],
            "keys": [key_public(k) for k in accounts.list_api_keys(session)],
            "roles": list(Role.__args__),
            "scopes": list(KeyScope.__args__),
            "new_key": new_key,
            "message": message,
            "error": error,
            "active_nav": "admin",
        },
        status_code=status_code,
    )
    response.headers["Cache-Control"] = "no-store"  # a new key is on this page once
    return response


@router.post("/admin/users", response_class=HTMLResponse, include_in_schema=False)
def admin_create_user(
    request: Request,
    session: SessionDep,
    username: Annotated[str, Form(max_length=200)] = "",
    password: Annotated[str, Form(max_length=2000)] = "",
    role: Annotated[str, Form(max_length=50)] = "annotator",
) -> Response:
    try:
        user = accounts.create_user(session, username, password, role)
    except ValueError as exc:
        return _admin(request, session, error=str(exc), status_code=422)
    return _admin(request, session, message=f"Created {user.username!r} ({user.role}).")


@router.post("/admin/users/{username}", response_class=HTMLResponse, include_in_schema=False)
def admin_update_user(
    request: Request,
    session: SessionDep,
    username: str,
    role: Annotated[str, Form(max_length=50)] = "",
    active: Annotated[str, Form(max_length=10)] = "",
) -> Response:
    try:
        body = UserUpdate(role=role or None, active={"1": True, "0": False}.get(active))
        update_user(username, body, session)
    except ApiError as exc:
        return _admin(request, session, error=exc.message, status_code=exc.status)
    except ValueError as exc:
        return _admin(request, session, error=str(exc), status_code=422)
    return _admin(request, session, message=f"Updated {username!r}.")


@router.post("/admin/keys", response_class=HTMLResponse, include_in_schema=False)
def admin_create_key(
    request: Request,
    session: SessionDep,
    scope: Annotated[str, Form(max_length=10)] = "plan",
    name: Annotated[str, Form(max_length=100)] = "",
) -> Response:
    caller = request.state.principal
    try:
        key, raw = accounts.create_api_key(session, scope, name, caller.name)
    except ValueError as exc:
        return _admin(request, session, error=str(exc), status_code=422)
    return _admin(request, session, new_key=raw, message=f"Created key {key.prefix}… ({scope}).")


@router.post("/admin/keys/{key_id}/revoke", response_class=HTMLResponse, include_in_schema=False)
def admin_revoke_key(request: Request, session: SessionDep, key_id: IdPath) -> Response:
    try:
        key = accounts.revoke_api_key(session, key_id)
    except LookupError as exc:
        return _admin(request, session, error=str(exc), status_code=404)
    return _admin(request, session, message=f"Revoked key {key.prefix}….")
