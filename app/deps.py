"""Dependencies of the route handlers, as `Annotated` aliases (handlers never reach for globals).

Everything a handler needs lives on `app.state`, set up by `app.main.create_app()`:
`settings`, `database`, `domain`, `models` (app.model_cache.ModelCache), `planner` (the
PlanService behind the micro-batcher). Handlers take these aliases; none reads app.state.

Permissions: every route declares what it needs with `require(permission)` (the REST API and
the pages) or `require_scope(scope)` (API-key clients such as POST /plan). These two factories
are THE single place where permissions are enforced: they call app.security.enforce (sessions,
API keys, roles; the matrix is app.security.permissions) without any route knowing how.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Annotated, Literal

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.config import Settings
from app.db import Database
from app.model_cache import ModelCache
from app.planning import PlanService
from app.security.enforce import authorize, authorize_scope
from app.security.principal import Principal
from ml.domain.domain import Domain

# What a person's role may do (app.security.permissions maps roles to these).
Permission = Literal["read", "annotate", "review", "jobs", "models", "domain", "admin"]
# What an API key may do: `plan` = POST /plan only; `api` = the REST API.
Scope = Literal["plan", "api"]


# The getters below only read app.state, so they are `async def`: FastAPI runs a plain `def`
# dependency in its thread pool, a thread hop per request per dependency for nothing.
# The sessions stay `def`: opening one may block on the database.


async def get_settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_database(request: Request) -> Database:
    return request.app.state.database


def get_session(request: Request) -> Iterator[Session]:
    """A write session: commits when the handler returns, rolls back when it raises."""
    with request.app.state.database.transaction() as session:
        yield session


def get_read_session(request: Request) -> Iterator[Session]:
    """A read-only session: never takes SQLite's write lock, so it never waits on a writer."""
    with request.app.state.database.transaction(readonly=True) as session:
        yield session


async def get_domain(request: Request) -> Domain:
    return request.app.state.domain


async def get_planner(request: Request) -> PlanService:
    return request.app.state.planner


async def get_models(request: Request) -> ModelCache:
    return request.app.state.models


SettingsDep = Annotated[Settings, Depends(get_settings)]
DatabaseDep = Annotated[Database, Depends(get_database)]
# scope="function": the commit runs before the response is sent. With the default ("request")
# FastAPI sends the response first, so a client could be told "saved" for a write that a crash
# right then loses (tests/test_conflicts.py::test_a_restart_loses_no_saved_work).
SessionDep = Annotated[Session, Depends(get_session, scope="function")]
ReadSessionDep = Annotated[Session, Depends(get_read_session)]
DomainDep = Annotated[Domain, Depends(get_domain)]
PlannerDep = Annotated[PlanService, Depends(get_planner)]
ModelCacheDep = Annotated[ModelCache, Depends(get_models)]


def require(permission: Permission) -> Callable[..., Principal]:
    """A dependency that lets the call through only with `permission` (app/security)."""

    async def check(request: Request) -> Principal:
        # 401 without a login or key, 403 when the role or key scope lacks `permission`, 403
        # for a cookie-carried change without its CSRF token. The matrix is
        # app.security.permissions; nothing else decides who may do what.
        return await authorize(request, permission)

    check.permission = permission  # type: ignore[attr-defined]  # read by the route-walking test
    return check


def require_scope(scope: Scope) -> Callable[..., Principal]:
    """A dependency for API-key clients: `Authorization: Bearer <key>` with `scope`.

    Whether POST /plan needs a key at all is `settings.plan_requires_key` (off in the demo).
    """

    async def check(request: Request) -> Principal:
        return await authorize_scope(request, scope)

    check.scope = scope  # type: ignore[attr-defined]
    return check
