"""Signing in and out of the browser UI: GET/POST /login, POST /logout, GET /api/session.

The login form carries a CSRF token of its own (a double-submit cookie signed with the
secret: a page on another site can neither read the cookie nor forge the field), so nobody can
sign a victim's browser into an attacker's account. A successful login starts a new session
(fixation is impossible: the token is always new) and sets the `aogplan_session` cookie
HttpOnly, SameSite=Lax, and Secure when the request came over HTTPS.
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Form, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response
from pydantic import BaseModel
from starlette.concurrency import run_in_threadpool

from app.deps import DatabaseDep, require
from app.security import accounts, tokens
from app.security.enforce import SESSION_COOKIE, caller_of, safe_next, secret_of
from app.templating import render

router = APIRouter(tags=["auth"])

LOGIN_CSRF_COOKIE = "aogplan_login_csrf"


class SessionPublic(BaseModel):
    name: str
    kind: str
    role: str | None = None
    scope: str | None = None
    permissions: list[str]
    csrf_token: str | None = None


def _address(request: Request) -> str:
    return request.client.host if request.client else "unknown"


def _secure(request: Request) -> bool:
    return request.url.scheme == "https"


def _login_csrf(request: Request, nonce: str) -> str:
    return tokens.csrf_token(secret_of(request), "login:" + nonce)


def _login_page(
    request: Request,
    *,
    next_url: str = "/",
    error: str | None = None,
    username: str = "",
    status_code: int = 200,
    headers: dict[str, str] | None = None,
) -> HTMLResponse:
    nonce = request.cookies.get(LOGIN_CSRF_COOKIE) or tokens.new_token()
    response = render(
        request,
        "login.html",
        {
            "login_csrf": _login_csrf(request, nonce),
            "next_url": next_url,
            "error": error,
            "username": username,
            "active_nav": None,
        },
        status_code=status_code,
    )
    response.set_cookie(
        LOGIN_CSRF_COOKIE,
        nonce,
        max_age=3600,
        httponly=True,
        samesite="strict",
        secure=_secure(request),
        path="/login",
    )
    for name, value in (headers or {}).items():
        response.headers[name] = value
    response.headers["Cache-Control"] = "no-store"
    return response


@router.get("/login", response_class=HTMLResponse, include_in_schema=False)
async def login_form(request: Request, next: str = "/") -> Response:
    """The sign-in form (a signed-in visitor goes straight on to `next`)."""
    caller = await caller_of(request)
    if caller.kind == "user":
        return RedirectResponse(safe_next(next), status_code=303)
    return _login_page(request, next_url=safe_next(next))


@router.post("/login", response_class=HTMLResponse, include_in_schema=False)
def login(
    request: Request,
    database: DatabaseDep,
    username: Annotated[str, Form(max_length=200)] = "",
    password: Annotated[str, Form(max_length=2000)] = "",
    csrf_token: Annotated[str, Form(max_length=200)] = "",
    next: Annotated[str, Form(max_length=2000)] = "/",
) -> Response:
    """Check the credentials (rate-limited per account and address); start a session."""
    next_url = safe_next(next)
    nonce = request.cookies.get(LOGIN_CSRF_COOKIE, "")
    if not nonce or not tokens.same(csrf_token, _login_csrf(request, nonce)):
        return _login_page(
            request,
            next_url=next_url,
            username=username,
            error="The form expired or came from another site. Please sign in again.",
            status_code=403,
        )
    if not username or not password:
        return _login_page(
            request,
            next_url=next_url,
            username=username,
            error="Enter your username and password.",
            status_code=422,
        )
    address = _address(request)
    refused: accounts.LoginRefused | None = None
    with database.transaction() as session:
        # Caught inside the transaction so that a failed attempt is recorded (committed).
        try:
            user = accounts.authenticate(session, username, password, address)
        except accounts.LoginRefused as exc:
            refused = exc
        else:
            token = accounts.start_session(session, user, address)
    if refused is not None:
        headers = {"Retry-After": str(refused.retry_after)} if refused.retry_after else None
        return _login_page(
            request,
            next_url=next_url,
            username=username,
            error=refused.message[0].upper() + refused.message[1:] + ".",
            status_code=refused.status,
            headers=headers,
        )
    response = RedirectResponse(next_url, status_code=303)
    response.set_cookie(
        SESSION_COOKIE,
        tokens.sign_session(secret_of(request), token),
        max_age=int(accounts.SESSION_LIFETIME.total_seconds()),
        httponly=True,
        samesite="lax",
        secure=_secure(request),
        path="/",
    )
    response.delete_cookie(LOGIN_CSRF_COOKIE, path="/login")
    return response


@router.post("/logout", include_in_schema=False, dependencies=[Depends(require("read"))])
async def logout(request: Request, database: DatabaseDep) -> Response:
    """End this browser's session (CSRF-checked like every change) and forget the cookie."""
    caller = await caller_of(request)
    if caller.session_token:
        token = caller.session_token

        def end() -> None:
            with database.transaction() as session:
                accounts.end_session(session, token)

        await run_in_threadpool(end)
    response = RedirectResponse("/login", status_code=303)
    response.delete_cookie(SESSION_COOKIE, path="/")
    return response


@router.get("/api/session", response_model=SessionPublic, dependencies=[Depends(require("read"))])
async def current_session(request: Request) -> dict[str, Any]:
    """Who is calling: name, role or key scope, permissions, and the session's CSRF token."""
    caller = await caller_of(request)
    return {
        "name": caller.name,
        "kind": caller.kind,
        "role": caller.role,
        "scope": caller.scope,
        "permissions": sorted(caller.permissions),
        "csrf_token": getattr(request.state, "csrf_token", None),
    }
