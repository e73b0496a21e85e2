"""The demo teaches itself: on the first start of an empty registry, enqueue the pipeline.

`aogplan serve --demo` (what `make run` runs) sets `auto_pipeline`; everything else (a
deployment, the test suite's servers) leaves it off, so no server starts training by
surprise. The pipeline is enqueued once: not when any model version exists, nor when a
pipeline job was ever enqueued (a user who cancelled it meant it). The in-process worker
then runs it; POST /plan answers as soon as its first model (the AOG-LSTM) is active, since
`decoder: "auto"` serves whichever model there is.
"""

from __future__ import annotations

import logging

from sqlalchemy import func, select

from app.db import Database
from app.jobs import queue
from app.models import Annotation, Job, ModelVersion

log = logging.getLogger(__name__)


def enqueue_first_pipeline(database: Database) -> int | None:
    """The id of the pipeline job enqueued now, or None when there is nothing to do."""
    with database.transaction() as session:
        if session.scalar(select(func.count()).select_from(ModelVersion)):
            return None
        if session.scalar(select(func.count()).select_from(Job).where(Job.kind == "pipeline")):
            return None
        if not session.scalar(select(func.count()).select_from(Annotation)):
            log.warning("auto pipeline: no annotations yet; annotate, then run the pipeline")
            return None
        job = queue.enqueue(session, "pipeline", {}, created_by="auto (first start)")
        log.info("auto pipeline: enqueued job %s (the first models of this installation)", job.id)
        return job.id
