"""GET /healthz (the process answers) and GET /readyz (it can serve: database and models)."""

from __future__ import annotations

import logging
from typing import Any

from fastapi import APIRouter, Request
from fastapi.responses import JSONResponse
from sqlalchemy import text

from app.deps import DatabaseDep, ModelCacheDep
from app.schemas import Health, Readiness
from ml.models import SERVED_KINDS

log = logging.getLogger(__name__)
router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> dict[str, str]:
    """Alive: the process answers (what a container HEALTHCHECK asks)."""
    return {"status": "ok"}


@router.get("/readyz", response_model=Readiness, responses={503: {"model": Readiness}})
def readyz(request: Request, database: DatabaseDep, cache: ModelCacheDep) -> Any:
    """Ready: the database answers and each model kind has an active version loaded (else 503)."""
    problems: list[str] = []
    database_ok = True
    try:
        with database.transaction(readonly=True) as session:
            session.execute(text("SELECT 1"))
    except Exception:  # noqa: BLE001 - any failure means "not ready", said in words
        # The route is public: the exception's text (host names, paths) goes to the log only.
        log.exception("readyz: the database did not answer")
        database_ok = False
        problems.append("database unreachable (the server log has why)")
    models: dict[str, int | None] = {}
    status = cache.status() if hasattr(cache, "status") else {}
    for kind in SERVED_KINDS:
        loaded = cache.get(kind)
        models[kind] = int(loaded.version) if loaded is not None else None
        if loaded is None:
            # ModelCache logged why it did not load (with the checkpoint's path); not said here.
            failed = (status.get(kind) or {}).get("error")
            problems.append(
                f"the active {kind} model did not load (the server log has why)"
                if failed
                else f"no active {kind} model loaded (run the 'pipeline' job)"
            )
    ready = database_ok and not problems
    body = {"ready": ready, "database": database_ok, "models": models, "problems": problems}
    planner = getattr(request.app.state, "planner", None)
    if planner is not None:
        workers = planner.workers
        body["planner_processes"] = {
            "configured": workers.count,
            "running": len(workers.workers),
            "lost": workers.lost,
        }
    return JSONResponse(body, status_code=200 if ready else 503)
