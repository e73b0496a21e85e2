"""The service's tables (SQLAlchemy 2). Every change here comes with an Alembic revision.

Entities, in the paper's words: a domain with its tasks, each task's and-or graph kept as
numbered versions (an edited AOG is a new version; annotations keep theirs); scenes with their
objects; annotations (or-node choices a person made, and the plan they yield); generated
samples (what the AOG-LSTM proposed for a pool scene, with every or-node distribution and the
uncertainty, and its review); jobs (the durable queue); model versions (the registry).
Annotator and reviewer names are free text: a signed-in person's name, or whatever an API
client names (app.security.enforce.recorded_as decides).
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy import (
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
    text,
)
from sqlalchemy.orm import Mapped, mapped_column, relationship

from app.models.base import Base, JSONType, UTCDateTime, utcnow
from ml.models import SERVED_KINDS

SPLITS = ("train", "val", "test", "test_unseen", "pool")
REVIEW_STATES = ("pending", "accepted", "corrected", "rejected")
JOB_STATES = ("queued", "running", "succeeded", "failed", "cancelled")
JOB_ACTIVE_STATES = ("queued", "running")
MODEL_KINDS = SERVED_KINDS
BLOB_KINDS = ("checkpoint", "image")


class Domain(Base):
    """A planning domain: its vocabulary and tasks (`ml.domain.Domain.to_dict()`)."""

    __tablename__ = "domains"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    definition: Mapped[dict] = mapped_column(JSONType)
    domain_hash: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)

    tasks: Mapped[list[Task]] = relationship(back_populates="domain", order_by="Task.index")


class Task(Base):
    __tablename__ = "tasks"
    __table_args__ = (UniqueConstraint("domain_id", "name"), UniqueConstraint("domain_id", "index"))

    id: Mapped[int] = mapped_column(primary_key=True)
    domain_id: Mapped[int] = mapped_column(ForeignKey("domains.id", ondelete="CASCADE"))
    index: Mapped[int] = mapped_column(Integer)  # 1-based, the paper's task number
    name: Mapped[str] = mapped_column(String(100))
    title: Mapped[str] = mapped_column(String(300))
    seen: Mapped[bool] = mapped_column(Boolean, default=True)
    current_version: Mapped[int] = mapped_column(Integer, default=1)

    domain: Mapped[Domain] = relationship(back_populates="tasks")
    versions: Mapped[list[TaskVersion]] = relationship(
        back_populates="task", order_by="TaskVersion.version"
    )


class TaskVersion(Base):
    """One version of a task's AOG; never edited in place once annotations use it."""

    __tablename__ = "task_versions"
    __table_args__ = (UniqueConstraint("task_id", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    task_id: Mapped[int] = mapped_column(ForeignKey("tasks.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    # The task as the domain file format holds it (ml.domain.Domain.to_dict()["tasks"][i]).
    definition: Mapped[dict] = mapped_column(JSONType)
    aog_hash: Mapped[str] = mapped_column(String(64))
    note: Mapped[str] = mapped_column(Text, default="")
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)

    task: Mapped[Task] = relationship(back_populates="versions")


class Scene(Base):
    """What is in one image: its objects (below) and the agent's position."""

    __tablename__ = "scenes"
    __table_args__ = (
        Index(None, "split", "id"),
        Index(None, "created_at"),
        Index(None, "task_id"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    # The benchmark/import row id ("train-00001"): makes seeding and re-imports idempotent.
    external_id: Mapped[str | None] = mapped_column(String(200), unique=True)
    name: Mapped[str] = mapped_column(String(300), default="")
    image: Mapped[str | None] = mapped_column(String(500))  # relative to data_dir
    width: Mapped[int | None] = mapped_column(Integer)
    height: Mapped[int | None] = mapped_column(Integer)
    split: Mapped[str] = mapped_column(String(20), default="pool")
    source: Mapped[str] = mapped_column(String(50), default="upload")
    # Benchmark rows are (scene, task) pairs: the task this scene was collected for. None =
    # every task (a pool scene without one is paired with all tasks for generation).
    task_id: Mapped[int | None] = mapped_column(ForeignKey("tasks.id", ondelete="SET NULL"))
    agent_x: Mapped[float] = mapped_column(Float, default=0.5)
    agent_y: Mapped[float] = mapped_column(Float, default=1.0)
    version: Mapped[int] = mapped_column(Integer, default=1)  # optimistic concurrency
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)

    objects: Mapped[list[SceneObject]] = relationship(
        back_populates="scene",
        order_by="SceneObject.position",
        cascade="all, delete-orphan",
        lazy="selectin",
    )
    task: Mapped[Task | None] = relationship()


class SceneObject(Base):
    __tablename__ = "scene_objects"
    __table_args__ = (Index(None, "scene_id", "position"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id", ondelete="CASCADE"))
    position: Mapped[int] = mapped_column(Integer, default=0)
    class_name: Mapped[str] = mapped_column(String(100))
    # bbox [x, y, w, h] normalized to the image, origin top-left (spec §2)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    w: Mapped[float] = mapped_column(Float)
    h: Mapped[float] = mapped_column(Float)
    attributes: Mapped[dict] = mapped_column(JSONType, default=dict)

    scene: Mapped[Scene] = relationship(back_populates="objects")


class Annotation(Base):
    """The or-node choices a person made for a (scene, task) on one AOG version."""

    __tablename__ = "annotations"
    __table_args__ = (
        UniqueConstraint("scene_id", "task_id"),
        Index(None, "task_id", "id"),
        Index(None, "updated_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id", ondelete="CASCADE"))
    task_id: Mapped[int] = mapped_column(ForeignKey("tasks.id", ondelete="CASCADE"))
    task_version_id: Mapped[int] = mapped_column(ForeignKey("task_versions.id"))
    choices: Mapped[list[int]] = mapped_column(JSONType)
    plan: Mapped[list[str]] = mapped_column(JSONType)  # ["move_to(cup)", ...]
    feasible: Mapped[bool] = mapped_column(Boolean)
    annotator: Mapped[str] = mapped_column(String(200), default="")
    comment: Mapped[str] = mapped_column(Text, default="")
    # human | import | oracle | review (a corrected generated sample)
    source: Mapped[str] = mapped_column(String(50), default="human")
    version: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)

    scene: Mapped[Scene] = relationship()
    task: Mapped[Task] = relationship()
    task_version: Mapped[TaskVersion] = relationship()


class GeneratedSample(Base):
    """An AOG-LSTM parse of a pool scene, waiting for review; ranked for the queue by the
    scores of ml.review_ranking (computed when it is generated and after each training)."""

    __tablename__ = "generated_samples"
    __table_args__ = (
        Index(None, "review_state", "uncertainty"),
        Index(None, "task_id", "uncertainty"),
        Index(None, "model_version_id", "uncertainty"),
        Index(None, "uncertainty"),
        Index(None, "review_state", "priority"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    scene_id: Mapped[int] = mapped_column(ForeignKey("scenes.id", ondelete="CASCADE"))
    task_id: Mapped[int] = mapped_column(ForeignKey("tasks.id", ondelete="CASCADE"))
    task_version_id: Mapped[int] = mapped_column(ForeignKey("task_versions.id"))
    model_version_id: Mapped[int | None] = mapped_column(
        ForeignKey("model_versions.id", ondelete="SET NULL")
    )
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    choices: Mapped[list[int]] = mapped_column(JSONType)
    distributions: Mapped[list[list[float]]] = mapped_column(JSONType)
    plan: Mapped[list[str]] = mapped_column(JSONType)
    feasible: Mapped[bool] = mapped_column(Boolean)
    uncertainty: Mapped[float] = mapped_column(Float)
    # The review queue's other signals (ml.review_ranking) and why, in words.
    disagreement: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    coverage: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    priority: Mapped[float] = mapped_column(Float, default=0.0, server_default="0")
    reasons: Mapped[list[str]] = mapped_column(JSONType, default=list)
    review_state: Mapped[str] = mapped_column(String(20), default="pending")
    reviewer: Mapped[str | None] = mapped_column(String(200))
    reviewed_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    # A corrected sample becomes an annotation; this points at it.
    annotation_id: Mapped[int | None] = mapped_column(
        ForeignKey("annotations.id", ondelete="SET NULL")
    )
    version: Mapped[int] = mapped_column(Integer, default=1)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)

    scene: Mapped[Scene] = relationship()
    task: Mapped[Task] = relationship()


class Job(Base):
    """A unit of background work in the durable queue (app/jobs/queue.py)."""

    __tablename__ = "jobs"
    __table_args__ = (
        Index(None, "state", "priority", "id"),
        Index(None, "kind", "state"),
        Index(None, "state", "lease_expires_at"),
        Index(None, "created_at"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(50))
    state: Mapped[str] = mapped_column(String(20), default="queued")
    params: Mapped[dict] = mapped_column(JSONType, default=dict)
    priority: Mapped[int] = mapped_column(Integer, default=0)  # higher first
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    max_attempts: Mapped[int] = mapped_column(Integer, default=3)
    # Renewed by the running worker's heartbeat; a claim sets a fresh token, so a worker that
    # lost its lease cannot write over the job's next attempt.
    lease_token: Mapped[str | None] = mapped_column(String(64))
    lease_expires_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    worker_id: Mapped[str | None] = mapped_column(String(200))
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    # {"step", "total", "loss", "metrics", "stage", "history": [{"step", "loss", ...}]}
    progress: Mapped[dict] = mapped_column(JSONType, default=dict)
    result: Mapped[dict | None] = mapped_column(JSONType)
    error: Mapped[str | None] = mapped_column(Text)
    created_by: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)


class JobLog(Base):
    """One log line of a job (append-only, so progress writes never rewrite the log)."""

    __tablename__ = "job_logs"
    __table_args__ = (Index(None, "job_id", "id"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"))
    attempt: Mapped[int] = mapped_column(Integer, default=0)
    at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    level: Mapped[str] = mapped_column(String(10), default="info")
    message: Mapped[str] = mapped_column(Text)


class ModelVersion(Base):
    """A trained model in the registry (app/registry.py): at most one active per kind."""

    __tablename__ = "model_versions"
    __table_args__ = (
        UniqueConstraint("kind", "version"),
        # One active version per kind, enforced by the database itself.
        Index(
            "uq_model_versions_active_kind",
            "kind",
            unique=True,
            sqlite_where=text("active"),
            postgresql_where=text("active"),
        ),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(50))
    version: Mapped[int] = mapped_column(Integer)
    checkpoint: Mapped[str] = mapped_column(String(500))  # relative to data_dir
    checksum: Mapped[str] = mapped_column(String(64))  # sha256 of the checkpoint file
    size_bytes: Mapped[int] = mapped_column(Integer, default=0)
    domain_hash: Mapped[str] = mapped_column(String(64), default="")
    config: Mapped[dict] = mapped_column(JSONType, default=dict)
    # {"annotations": [ids], "samples": [ids], "benchmark": "..."}: what it was trained on
    data_ids: Mapped[dict] = mapped_column(JSONType, default=dict)
    metrics: Mapped[dict] = mapped_column(JSONType, default=dict)  # {split: {metric: value}}
    history: Mapped[list] = mapped_column(JSONType, default=list)  # training curve
    job_id: Mapped[int | None] = mapped_column(ForeignKey("jobs.id", ondelete="SET NULL"))
    active: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    activated_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


class Blob(Base):
    """Bytes every process sharing the database can read: model checkpoints and scene images,
    stored once under their sha256 (app/storage/blobs.py). Local files are only a cache."""

    __tablename__ = "blobs"

    sha256: Mapped[str] = mapped_column(String(64), primary_key=True)
    kind: Mapped[str] = mapped_column(String(20))  # BLOB_KINDS
    size_bytes: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary, deferred=True)  # BLOB / bytea
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    # The last write that referred to these bytes; unreferenced blobs are deleted only once
    # this is older than the grace period (a writer may be about to refer to them).
    touched_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
