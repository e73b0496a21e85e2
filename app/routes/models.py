"""/api/models: the model registry's versions per kind, with their metrics; activate one or
roll back. A newly activated version is loaded in the background and swapped in; requests are
served by the previous one until it has loaded.
"""

from __future__ import annotations

import threading
from typing import Any

from fastapi import APIRouter, Depends

from app import registry
from app.deps import ModelCacheDep, ReadSessionDep, SessionDep, SettingsDep, require
from app.model_cache import ModelCache
from app.schemas import (
    ErrorResponse,
    ModelKind,
    ModelVersionDetail,
    ModelVersionPublic,
    ModelVersionsPublic,
    VersionPath,
)

router = APIRouter(prefix="/api/models", tags=["models"])

NOT_FOUND = {404: {"model": ErrorResponse, "description": "No such model version."}}


def _public(models: ModelCache, row: Any, *, detail: bool = False) -> dict[str, Any]:
    body = registry.version_public(row)
    loaded = models.get(row.kind)
    body["loaded"] = loaded is not None and loaded.version_id == row.id
    if detail:
        body["history"] = row.history or []
    return body


def _reload_soon(models: ModelCache) -> None:
    # Off the request path: loading a checkpoint takes a while; the cache swaps when ready.
    threading.Thread(target=models.refresh, name="model-cache-refresh", daemon=True).start()


@router.get("", response_model=ModelVersionsPublic, dependencies=[Depends(require("read"))])
def list_models(
    models: ModelCacheDep, session: ReadSessionDep, kind: ModelKind | None = None
) -> dict[str, Any]:
    """Every version, per kind, newest first; which is active and which this process serves."""
    rows = registry.list_versions(session, kind)
    return {"data": [_public(models, r) for r in rows], "count": len(rows)}


@router.get(
    "/{kind}/{version}",
    response_model=ModelVersionDetail,
    dependencies=[Depends(require("read"))],
    responses=NOT_FOUND,
)
def get_model(
    models: ModelCacheDep, kind: ModelKind, version: VersionPath, session: ReadSessionDep
) -> Any:
    """One version: its config, the data it saw, its metrics per split and training curve."""
    return _public(models, registry.get_version(session, kind, version), detail=True)


@router.post(
    "/{kind}/{version}/activate",
    response_model=ModelVersionPublic,
    dependencies=[Depends(require("models"))],
    responses={
        **NOT_FOUND,
        409: {"model": ErrorResponse, "description": "Its checkpoint is missing or corrupt."},
    },
)
def activate_model(
    models: ModelCacheDep,
    kind: ModelKind,
    version: VersionPath,
    session: SessionDep,
    settings: SettingsDep,
) -> Any:
    """Make this version the active one of its kind (also how to roll back to an older one)."""
    row = registry.activate(session, settings, kind, version)
    session.commit()  # before the reload below reads the registry
    _reload_soon(models)
    return _public(models, row)


@router.post(
    "/{kind}/rollback",
    response_model=ModelVersionPublic,
    dependencies=[Depends(require("models"))],
    responses={409: {"model": ErrorResponse, "description": "No earlier active version."}},
)
def roll_back(
    models: ModelCacheDep, kind: ModelKind, session: SessionDep, settings: SettingsDep
) -> Any:
    """Re-activate the version that was active before the current one."""
    row = registry.roll_back(session, settings, kind)
    session.commit()
    _reload_soon(models)
    return _public(models, row)
