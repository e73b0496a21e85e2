"""The FastAPI application: `create_app(settings)` builds it; `aogplan serve` runs it.

On start (lifespan): migrate the database, load the domain, start the ModelCache
(it loads the active models and hot-swaps newly activated ones), start the /plan
micro-batcher, and start the in-process job worker if the settings ask for one.
"""

from __future__ import annotations

import importlib
import json
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, HTTPException, params
from fastapi.routing import APIRoute, iter_route_contexts
from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from app import registry
from app.config import Settings, get_settings
from app.db import get_database, upgrade
from app.errors import ApiError, install_error_handlers
from app.gc_tuning import tune_gc
from app.jobs.autostart import enqueue_first_pipeline
from app.jobs.worker import start_in_process_worker
from app.model_cache import ModelCache
from app.planning import PlanService
from app.security.install import install_security
from app.storage import blobs
from app.storage import domain as stored_domain
from app.storage.errors import NotFound
from ml.domain.folder import load_domain_with_sources
from ml.household import DOMAIN_DIR as HOUSEHOLD_DIR

log = logging.getLogger("app")

# Routers, in the order their paths are matched.
ROUTERS = [
    "app.routes.health",
    "app.routes.plan",
    "app.routes.tasks",
    "app.routes.domain",
    "app.routes.scenes",
    "app.routes.annotations",
    "app.routes.samples",
    "app.routes.jobs",
    "app.routes.models",
    "app.routes.transfer",
    "app.routes.auth",
    "app.routes.accounts",
    "app.routes.deletions",
    "app.routes.pages",
]

# Bodies larger than this are refused with 413 before they are read into memory. Uploads
# (multipart: images, JSONL, COCO) get the larger limit.
MAX_JSON_BYTES = 4 * 1024 * 1024
MAX_UPLOAD_BYTES = 64 * 1024 * 1024

OPENAPI_DESCRIPTION = """Plans for household tasks from a scene, with the knowledge and-or
graphs (AOGs) of "Neural Task Planning with And-Or Graph Representations".

* `POST /plan` and `POST /plan/batch`: the planning contract (docs/api.md).
* `/api/...`: scenes, annotations, tasks, generated samples and their review, background jobs,
  model versions.
* Errors share one shape: `{"error": {"code", "message", "fields": [{"loc", "msg", "allowed"}]}}`.
"""


class BodySizeLimit:
    """Refuses a request body over the limit with a JSON 413, whether or not it is chunked.

    The larger upload limit holds only for the routes that take files (`upload_paths`), and
    only for a multipart body: what a client declares as its Content-Type cannot buy a JSON
    route 64 MiB of reading before the permission check.
    """

    def __init__(
        self, app: ASGIApp, json_limit: int, upload_limit: int, upload_paths: frozenset[str]
    ) -> None:
        self.app, self.json_limit, self.upload_limit = app, json_limit, upload_limit
        self.upload_paths = upload_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        content_type = headers.get(b"content-type", b"").decode("latin-1")
        uploading = content_type.startswith("multipart/") and scope["path"] in self.upload_paths
        limit = self.upload_limit if uploading else self.json_limit
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > limit:
            await self._refuse(send, limit)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    # FastAPI re-raises an HTTPException from body reading as it is, and the
                    # error handlers render it as the JSON 413.
                    raise HTTPException(413, _too_large(limit))
            return message

        await self.app(scope, limited_receive, send)

    @staticmethod
    async def _refuse(send: Send, limit: int) -> None:
        body = json.dumps(ApiError(413, _too_large(limit)).body()).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})


def _too_large(limit: int) -> str:
    return f"request body over the limit of {limit} bytes"


def _upload_paths(app: FastAPI) -> frozenset[str]:
    """The paths of the routes that take a file (an `UploadFile` body field)."""
    return frozenset(
        context.path
        for context in iter_route_contexts(app.routes)
        if isinstance(context.original_route, APIRoute)
        and any(isinstance(p.field_info, params.File) for p in context.dependant.body_params)
    )


def _include_routers(app: FastAPI) -> None:
    # Imported by name so that ROUTERS reads as the list; a missing one is a broken install.
    for name in ROUTERS:
        app.include_router(importlib.import_module(name).router)


def _start_services(app: FastAPI, settings: Settings) -> list[Any]:
    """Migrate, load the domain and the models, start the worker; what to stop on shutdown."""

    database = get_database(settings)
    if settings.migrate_on_start:
        upgrade(database)
    with database.transaction() as session:
        try:
            domain = stored_domain.current_domain(session)
        except NotFound:
            # A fresh database serves the bundled household domain (`seed-demo` adds data).
            stored_domain.install_domain(session, *load_domain_with_sources(HOUSEHOLD_DIR))
            domain = stored_domain.current_domain(session)
    registry.clean_stray_files(database, settings)
    blobs.collect_garbage(database, grace_seconds=settings.blob_grace_seconds)
    models = ModelCache(database, settings, domain)
    try:
        models.refresh()
    except Exception:  # noqa: BLE001 - the service still starts; /readyz says what is missing
        log.exception("loading the active models failed; /plan answers 503 until they load")
    models.start()
    app.state.database, app.state.domain, app.state.models = database, domain, models
    stoppable: list[Any] = [models]
    if settings.auto_pipeline:
        enqueue_first_pipeline(database)
    worker = start_in_process_worker(settings, database)
    if worker is not None:
        stoppable.append(worker)
    return stoppable


def operation_id(route: APIRoute) -> str:
    """A route's OpenAPI operation id: its handler's name (`plan`, `plan_batch`), which is what
    a generated client calls; FastAPI's default appends the path and method (`plan_plan_post`).
    Handler names are unique across the routers (tests/test_openapi_client.py)."""
    return route.name


def create_app(settings: Settings | None = None) -> FastAPI:
    """The application for `settings` (default: the environment's)."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        stoppable = _start_services(app, settings)
        planner = PlanService(
            app.state.domain,
            app.state.models,
            max_batch_size=settings.plan_batch_max_size,
            max_wait_ms=settings.plan_batch_max_wait_ms,
            batching=settings.plan_batching,
            inline_lone=settings.plan_inline_lone,
            torch_threads=settings.plan_torch_threads,
            workers=settings.plan_workers or 0,
        )
        await planner.start()
        app.state.planner = planner
        tune_gc()
        try:
            yield
        finally:
            await planner.stop()
            for service in reversed(stoppable):
                service.stop()

    app = FastAPI(
        title="aogplan",
        version="0.1.0",
        description=OPENAPI_DESCRIPTION,
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
    )
    app.state.settings = settings
    install_error_handlers(app)
    _include_routers(app)
    app.add_middleware(
        BodySizeLimit,
        json_limit=MAX_JSON_BYTES,
        upload_limit=MAX_UPLOAD_BYTES,
        upload_paths=_upload_paths(app),
    )
    # Last, so that its headers middleware wraps every response (413s included).
    install_security(app, settings)
    if settings.trusted_proxies:
        # Outermost: everything inside sees the client's address and scheme, not the proxy's.
        app.add_middleware(ProxyHeadersMiddleware, trusted_hosts=settings.trusted_proxies)
    return app
