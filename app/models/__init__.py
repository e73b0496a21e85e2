"""The service's tables (SQLAlchemy 2), gathered on one metadata for Alembic and create_all.

- `base`: the declarative base, UTC datetimes, the JSON column type.
- `tables`: domain, tasks and their AOG versions, scenes, annotations, generated samples, jobs,
  model versions, the shared store's blobs.
- `accounts`: users, login sessions, API keys, login attempts.
- `audit`: deleted scenes and annotations, with who deleted them and what they held.

Every change to a table comes with an Alembic revision (migrations/).
"""

from app.models.accounts import ROLES, SCOPES, ApiKey, LoginAttempt, LoginSession, User
from app.models.audit import Deletion
from app.models.base import NAMING, Base, JSONType, UTCDateTime, utcnow
from app.models.tables import (
    BLOB_KINDS,
    JOB_ACTIVE_STATES,
    JOB_STATES,
    MODEL_KINDS,
    REVIEW_STATES,
    SPLITS,
    Annotation,
    Blob,
    Domain,
    GeneratedSample,
    Job,
    JobLog,
    ModelVersion,
    Scene,
    SceneObject,
    Task,
    TaskVersion,
)

__all__ = [
    "Deletion",
    "BLOB_KINDS",
    "Blob",
    "JOB_ACTIVE_STATES",
    "JOB_STATES",
    "MODEL_KINDS",
    "NAMING",
    "REVIEW_STATES",
    "ROLES",
    "SCOPES",
    "SPLITS",
    "Annotation",
    "ApiKey",
    "Base",
    "Domain",
    "GeneratedSample",
    "JSONType",
    "Job",
    "JobLog",
    "LoginAttempt",
    "LoginSession",
    "ModelVersion",
    "Scene",
    "SceneObject",
    "Task",
    "TaskVersion",
    "UTCDateTime",
    "User",
    "utcnow",
]
