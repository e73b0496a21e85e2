"""Who is calling, and may they: what `app.deps.require` and `require_scope` run per request.

A caller is one of
- an API-key client: `Authorization: Bearer aog_...` (an unknown or revoked key is a 401,
  never a fall-back to anonymous);
- a signed-in person: the `aogplan_session` cookie (HMAC-signed; its sha256 is looked up);
- anonymous.
Then: anonymous on a permission route -> 401 (a browser page -> 303 to /login); a role or
scope without the permission -> 403 naming both; a state-changing request carried by the
session cookie without the session's CSRF token (`X-CSRF-Token` header, or a `csrf_token` form
field) -> 403. Key clients need no CSRF token: a browser never attaches a bearer key by itself.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any
from urllib.parse import quote

from fastapi import Request
from starlette.concurrency import run_in_threadpool

from app.errors import ApiError
from app.security import accounts, tokens
from app.security.credential_cache import CredentialCache, local_changes
from app.security.permissions import ROLE_PERMISSIONS, SCOPE_PERMISSIONS
from app.security.principal import Principal
from app.security.secret import session_secret

SESSION_COOKIE = "aogplan_session"
CSRF_HEADER = "x-csrf-token"
CSRF_FIELD = "csrf_token"
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class Caller(Principal):
    """The principal of a request: a person (role), an API key (scope) or anonymous."""

    def __init__(
        self,
        name: str = "anonymous",
        role: str | None = None,
        *,
        kind: str = "anonymous",
        user_id: int | None = None,
        key_id: int | None = None,
        scope: str | None = None,
        session_token: str | None = None,
    ) -> None:
        super().__init__(name, role)
        self.kind, self.user_id, self.key_id = kind, user_id, key_id
        self.scope, self.session_token = scope, session_token

    @property
    def permissions(self) -> frozenset[str]:
        if self.kind == "user":
            return ROLE_PERMISSIONS.get(self.role or "", frozenset())
        if self.kind == "key":
            return SCOPE_PERMISSIONS.get(self.scope or "", frozenset())
        return frozenset()

    @property
    def is_admin(self) -> bool:
        return "admin" in self.permissions

    def who(self) -> str:
        if self.kind == "user":
            return f"user {self.name!r} (role {self.role})"
        if self.kind == "key":
            return f"API key {self.name!r} (scope {self.scope})"
        return "anonymous"


ANONYMOUS = Caller()


class PageForbidden(Exception):
    """A signed-in person asked for a page their role may not see: answered with a 403 page."""

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message


class LoginRequired(Exception):
    """An anonymous browser asked for a page: answered with a redirect to the login form."""

    def __init__(self, next_url: str) -> None:
        super().__init__(next_url)
        self.next_url = next_url


def secret_of(request: Request) -> str:
    state = request.app.state
    secret = getattr(state, "session_secret", None)
    if secret is None:
        secret = state.session_secret = session_secret(state.settings)
    return secret


def credential_cache(request: Request) -> CredentialCache:
    state = request.app.state
    cache = getattr(state, "credential_cache", None)
    if cache is None:
        cache = state.credential_cache = CredentialCache(state.settings.auth_cache_seconds)
    return cache


def _credential(request: Request) -> tuple[str, str | None] | None:
    """(sha256 of the credential, the session token or None for a key); None: anonymous.

    No I/O: a malformed Authorization header is a 401 here, a forged cookie is anonymous."""
    authorization = request.headers.get("authorization")
    if authorization is not None:
        scheme, _, raw = authorization.partition(" ")
        if scheme.lower() != "bearer" or not raw.strip():
            raise _unauthorized("the Authorization header must be 'Bearer <API key>'")
        return tokens.digest(raw.strip()), None
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        token = tokens.unsign_session(secret_of(request), cookie)
        if token is not None:
            return tokens.digest(token), token
    return None


def _lookup(request: Request, digest: str, session_token: str | None) -> Caller:
    """Resolve the caller from the database, and cache it when valid (runs in a worker thread)."""
    database = request.app.state.database
    cache = credential_cache(request)
    # The cache trusts an entry from the moment this read begins: a change committed after
    # the read's snapshot is at most `seconds` older than the entry's end.
    changes_before, read_started = local_changes(), time.monotonic()
    if session_token is None:
        raw = request.headers["authorization"].partition(" ")[2].strip()
        key = accounts.lookup_api_key(database, raw)
        if key is None:
            raise _unauthorized("invalid or revoked API key")
        key_id, prefix, scope = key
        caller = Caller(prefix, kind="key", key_id=key_id, scope=scope)
        cache.put(digest, caller, read_started, changes_before)
        return caller
    with database.transaction(readonly=True) as session:
        row = accounts.find_session(session, session_token)
        if row is None:
            return ANONYMOUS
        caller = Caller(
            row.user.username,
            row.user.role,
            kind="user",
            user_id=row.user.id,
            session_token=session_token,
        )
        cache.put(digest, caller, read_started, changes_before, row.expires_at)
        return caller


async def caller_of(request: Request) -> Caller:
    """The request's caller, resolved once per request (from the cache when it can be)."""
    caller = getattr(request.state, "principal", None)
    if isinstance(caller, Caller):
        return caller
    credential = _credential(request)
    if credential is None:
        caller = ANONYMOUS
    else:
        digest, session_token = credential
        caller = credential_cache(request).get(digest)
        if caller is None:
            caller = await _shared_lookup(request, digest, session_token)
    request.state.principal = caller
    if caller.kind == "user":
        # What the templates show and send back (app/templating.py reads these).
        request.state.user = caller
        request.state.csrf_token = tokens.csrf_token(secret_of(request), caller.session_token)
    return caller


async def _shared_lookup(request: Request, digest: str, session_token: str | None) -> Caller:
    """`_lookup` in a worker thread, one at a time per credential: requests that miss the
    cache while a lookup of the same credential runs wait for its answer. When an entry's
    second is up under load, every request in flight with that key missed it at once and
    each read the database (64 clients: up to 64 thread hops and reads a second, a fifth of
    POST /plan/validate's CPU). A request that comes after a local change (a revocation made
    by this process) does not join a lookup begun before it."""
    state = request.app.state
    pending = getattr(state, "credential_lookups", None)
    if pending is None:
        pending = state.credential_lookups = {}
    key = (digest, local_changes())
    lookup = pending.get(key)
    if lookup is None:
        lookup = asyncio.ensure_future(run_in_threadpool(_lookup, request, digest, session_token))
        pending[key] = lookup
        lookup.add_done_callback(lambda done: _lookup_done(pending, key, done))
    # Shielded: a waiter that goes away (its client hung up) leaves the lookup to the others.
    return await asyncio.shield(lookup)


def _lookup_done(pending: dict, key: tuple[str, int], done: asyncio.Future) -> None:
    if pending.get(key) is done:
        del pending[key]
    if not done.cancelled():
        done.exception()  # retrieved here: every waiter may have gone


def _unauthorized(message: str) -> ApiError:
    return ApiError(401, message, headers={"WWW-Authenticate": 'Bearer realm="aogplan"'})


def _is_page(request: Request) -> bool:
    route = request.scope.get("route")
    return (
        request.method in ("GET", "HEAD")
        and route is not None
        and not getattr(route, "include_in_schema", True)
    )


async def check_csrf(request: Request, caller: Caller) -> None:
    """Refuse a state-changing cookie-authenticated request without the session's token."""
    if request.method in SAFE_METHODS or caller.kind != "user" or caller.session_token is None:
        return
    presented = request.headers.get(CSRF_HEADER)
    if not presented:
        content_type = request.headers.get("content-type", "")
        if content_type.startswith(("application/x-www-form-urlencoded", "multipart/form-data")):
            form = await request.form()
            value = form.get(CSRF_FIELD)
            presented = value if isinstance(value, str) else None
    if not tokens.csrf_matches(secret_of(request), caller.session_token, presented):
        raise ApiError(
            403,
            "CSRF token missing or wrong: send the page's token as the X-CSRF-Token header "
            "(or a csrf_token form field); reload the page to get a fresh one",
            code="csrf_failed",
        )


async def authorize(request: Request, permission: str) -> Caller:
    """The caller, if they hold `permission`; else the 401/403 (or login redirect)."""
    caller = await caller_of(request)
    if caller.kind == "anonymous":
        if _is_page(request):
            raise LoginRequired(_next_url(request))
        raise _unauthorized(f"sign in or send an API key: this needs the {permission!r} permission")
    if permission not in caller.permissions:
        if _is_page(request):
            raise PageForbidden(f"This page needs the {permission!r} permission; {caller.who()}.")
        raise ApiError(
            403,
            f"{caller.who()} lacks the {permission!r} permission",
            detail={"permission": permission, "role": caller.role, "scope": caller.scope},
        )
    await check_csrf(request, caller)
    return caller


async def authorize_scope(request: Request, scope: str) -> Caller:
    """For API-key routes (POST /plan): a key with `scope` (or broader), or a signed-in person.

    `settings.plan_requires_key` False (the demo) lets anyone call the `plan` scope's routes.
    """
    caller = await caller_of(request)
    if scope == "plan" and not request.app.state.settings.plan_requires_key:
        if caller.kind == "user":
            await check_csrf(request, caller)
        return caller
    if caller.kind == "anonymous":
        raise _unauthorized(f"send 'Authorization: Bearer <key>' with a key of scope {scope!r}")
    if scope not in caller.permissions:
        raise ApiError(
            403,
            f"{caller.who()} may not call this: it needs scope {scope!r}",
            detail={"scope_needed": scope, "scope": caller.scope, "role": caller.role},
        )
    await check_csrf(request, caller)
    return caller


def _next_url(request: Request) -> str:
    path = request.url.path
    if request.url.query:
        path += "?" + request.url.query
    return "/login?next=" + quote(path, safe="")


def safe_next(value: Any) -> str:
    """A post-login redirect target: only a path on this site (no `//host`, no scheme)."""
    if not isinstance(value, str) or not value.startswith("/") or value.startswith("//"):
        return "/"
    if "\\" in value or any(ord(c) < 32 for c in value):
        return "/"
    return value


def recorded_as_caller(caller: Principal) -> str:
    """The name a caller's own work is filed under: a person's name, or `key <prefix>`."""
    if isinstance(caller, Caller) and caller.kind == "key":
        return f"key {caller.name}"
    return caller.name


def recorded_as(request: Request, claimed: str | None) -> str | None:
    """The name an annotation or review is recorded under.

    A signed-in person is always recorded as themselves, whatever the body claims (nobody can
    file work under a colleague's name). A program with an API key may name the person it acts
    for (an import, say); without one it is recorded by its key's prefix.
    """
    caller = getattr(request.state, "principal", None)
    if isinstance(caller, Caller) and caller.kind == "user":
        return caller.name
    if isinstance(caller, Caller) and caller.kind == "key" and not claimed:
        return f"key {caller.name}"
    return claimed
