"""What was deleted, by whom, and the rows themselves: a delete cascades to other people's work
(a scene takes its annotations and generated samples with it), so it leaves this trace."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import Index, Integer, String
from sqlalchemy.orm import Mapped, mapped_column

from app.models.base import Base, JSONType, UTCDateTime, utcnow


class Deletion(Base):
    """One deleted scene or annotation, with everything the delete removed (`snapshot`)."""

    __tablename__ = "deletions"
    __table_args__ = (Index(None, "kind", "row_id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(20))  # "scene" or "annotation"
    row_id: Mapped[int] = mapped_column(Integer)
    deleted_by: Mapped[str] = mapped_column(String(200))
    deleted_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    # The deleted row as the API showed it, plus what went with it (a scene's annotations
    # and generated samples), so that it can be read back or re-created.
    snapshot: Mapped[dict] = mapped_column(JSONType)
