"""Hooks the security layer into an app: headers middleware, the login redirect, first admin.

`create_app()` calls `install_security(app, settings)` once; everything else (who may call
what) happens in the `app.deps.require` / `require_scope` dependencies of each route.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.responses import RedirectResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.concurrency import run_in_threadpool

from app.config import Settings
from app.security.bootstrap import ensure_first_admin
from app.security.enforce import LoginRequired, PageForbidden
from app.security.headers import SecurityHeaders
from app.security.secret import session_secret
from app.templating import render


def install_security(app: FastAPI, settings: Settings) -> None:
    app.add_middleware(SecurityHeaders)
    _document_security(app)

    @app.exception_handler(LoginRequired)
    async def _login_required(_request: Request, exc: LoginRequired) -> RedirectResponse:
        return RedirectResponse(exc.next_url, status_code=303)

    @app.exception_handler(PageForbidden)
    async def _page_forbidden(request: Request, exc: PageForbidden) -> Response:

        return render(request, "forbidden.html", {"message": exc.message}, status_code=403)

    # Runs inside the app's own lifespan, after it migrated the database.
    inner = app.router.lifespan_context

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[Any]:
        async with inner(app) as state:
            app.state.session_secret = await run_in_threadpool(session_secret, settings)
            await run_in_threadpool(ensure_first_admin, app.state.database, settings)
            yield state

    app.router.lifespan_context = lifespan


def _declared(dependant: Any) -> str | None:
    """The permission or scope a route's dependencies check (None: a public route)."""
    call = dependant.call
    for attribute in ("permission", "scope"):
        if call is not None and hasattr(call, attribute):
            return getattr(call, attribute)
    for sub in dependant.dependencies:
        found = _declared(sub)
        if found is not None:
            return found
    return None


def route_permissions(app: FastAPI) -> dict[tuple[str, str], str | None]:
    """{(METHOD, path): permission} for every HTTP route, included routers too."""

    found: dict[tuple[str, str], str | None] = {}
    for context in iter_route_contexts(app.routes):
        if isinstance(context.original_route, APIRoute):
            permission = _declared(context.dependant)
            for method in context.methods or ():
                found[(method, context.path)] = permission
    return found


def _error(description: str) -> dict[str, Any]:
    ref = {"$ref": "#/components/schemas/ErrorResponse"}
    return {"description": description, "content": {"application/json": {"schema": ref}}}


def _document_security(app: FastAPI) -> None:
    """The OpenAPI spec says what each operation needs and the answers the layers add.

    Per operation: its permission (text and `x-permission`), the credentials it takes, and the
    401/403 of the permission check, the 400 of a body that is not JSON or multipart at all,
    the 413 of the body limit; FastAPI's default 422 schema becomes the service's error shape.
    """
    original = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema:
            return app.openapi_schema
        spec = original()
        components = spec.setdefault("components", {})
        components.setdefault("securitySchemes", {}).update(
            {
                "apiKey": {"type": "http", "scheme": "bearer", "description": "aog_... key"},
                "session": {"type": "apiKey", "in": "cookie", "name": "aogplan_session"},
            }
        )
        has_error_shape = "ErrorResponse" in components.get("schemas", {})
        permissions = route_permissions(app)
        for path, operations in spec.get("paths", {}).items():
            for method, operation in operations.items():
                permission = permissions.get((method.upper(), path))
                responses = operation.setdefault("responses", {})
                if has_error_shape:
                    if permission is not None:
                        responses.setdefault("401", _error("No valid session or API key."))
                        responses.setdefault("403", _error(f"Lacks the {permission!r} permission."))
                    if "requestBody" in operation:
                        responses.setdefault("400", _error("The body is not valid JSON/multipart."))
                        responses.setdefault("413", _error("The body is over the size limit."))
                    invalid = responses.get("422", {}).get("content", {}).get("application/json")
                    if invalid and "HTTPValidationError" in str(invalid.get("schema")):
                        responses["422"] = _error("Invalid input: names the field.")
                if permission is not None:
                    operation["x-permission"] = permission
                    operation["security"] = [{"apiKey": []}, {"session": []}]
                    note = f"Needs the `{permission}` permission (SECURITY.md)."
                    operation["description"] = (
                        operation.get("description", "") + "\n\n" + note
                    ).strip()
        return spec

    app.openapi = openapi  # type: ignore[method-assign]
