"""/api/deletions: the log of deleted scenes and annotations, with what each delete removed
(admin only). A delete needs the version read; this is what is left of it afterwards."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query
from pydantic import BaseModel, Field

from app.deps import ReadSessionDep, require
from app.schemas import Limit, Offset
from app.storage import deletions

router = APIRouter(
    prefix="/api/deletions", tags=["deletions"], dependencies=[Depends(require("admin"))]
)


class DeletionPublic(BaseModel):
    id: int
    kind: str = Field(description="`scene` or `annotation`.")
    row_id: int = Field(description="The deleted row's id.")
    deleted_by: str
    deleted_at: dt.datetime
    snapshot: dict[str, Any] = Field(
        description="The deleted row as the API showed it; for a scene also its annotations "
        "and generated samples."
    )


class DeletionsPublic(BaseModel):
    data: list[DeletionPublic]
    count: int


@router.get("", response_model=DeletionsPublic)
def list_deletions(
    session: ReadSessionDep,
    limit: Annotated[Limit, Query()] = 50,
    offset: Annotated[Offset, Query()] = 0,
) -> dict[str, Any]:
    """Deleted scenes and annotations, newest first, with who deleted them and what they held."""
    rows, total = deletions.list_deletions(session, limit=limit, offset=offset)
    return {"data": [deletions.deletion_public(r) for r in rows], "count": total}
