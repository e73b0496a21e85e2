"""Hooks the security layer into an app: headers middleware, the login redirect, first admin.

`create_app()` calls `install_security(app, settings)` once; everything else (who may call
what) happens in the `app.deps.require` / `require_scope` dependencies of each route.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import RedirectResponse
from starlette.concurrency import run_in_threadpool

from app.config import Settings
from app.security.enforce import LoginRequired
from app.security.headers import SecurityHeaders


def install_security(app: FastAPI, settings: Settings) -> None:
    app.add_middleware(SecurityHeaders)

    @app.exception_handler(LoginRequired)
    async def _login_required(_request: Request, exc: LoginRequired) -> RedirectResponse:
        return RedirectResponse(exc.next_url, status_code=303)

    # Runs inside the app's own lifespan, after it migrated the database.
    inner = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[Any]:
        async with inner(app) as state:
            from app.security.bootstrap import ensure_first_admin
            from app.security.secret import session_secret

            app.state.session_secret = await run_in_threadpool(session_secret, settings)
            await run_in_threadpool(ensure_first_admin, app.state.database, settings)
            yield state

    app.router.lifespan_context = lifespan
