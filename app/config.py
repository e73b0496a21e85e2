"""The service's settings: one object, read from `AOGPLAN_*` environment variables.

Nothing else in the code base reads `os.environ`; everything that varies between a laptop
demo, the test suite and a deployment with PostgreSQL and several workers is here.
`get_settings()` returns the process-wide instance (tests build their own `Settings(...)`).
"""

from __future__ import annotations

import ipaddress
import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.security.secret import check_production_secret

Environment = Literal["development", "production", "test"]


class Settings(BaseSettings):
    """Every setting of the service; the environment variable is `AOGPLAN_<NAME>`."""

    model_config = SettingsConfigDict(env_prefix="AOGPLAN_", extra="ignore")

    environment: Environment = "development"
    data_dir: Path = Field(
        default=Path("var"),
        description="the SQLite file, benchmark files, a cache of stored images and checkpoints",
    )
    database_url: str = Field(
        default="",
        description="SQLAlchemy URL; empty = sqlite:///<data_dir>/aogplan.db. "
        "PostgreSQL: postgresql+psycopg://user@host/dbname",
    )
    # Signs session cookies and CSRF tokens. Required in production (a missing or placeholder
    # value is refused below); elsewhere an empty one means a random key kept in
    # <data_dir>/secret_key (app/security/secret.py), never a constant in the code.
    secret_key: str = Field(default="", repr=False)
    # The first admin, created on a start that finds no users (read once; see SECURITY.md).
    admin_username: str = "admin"
    admin_password: SecretStr | None = Field(default=None, repr=False)
    migrate_on_start: bool = Field(default=True, description="alembic upgrade head on start")
    sqlite_busy_timeout_ms: int = Field(default=30_000, ge=0)

    # POST /plan micro-batching (app.batching; measured in docs/benchmarks.md).
    plan_batch_max_size: int = Field(default=64, ge=1, le=4096)
    # 5 ms: in a closed loop a client answered by one batch needs a few ms to come back; with
    # 2 ms eight clients split into two groups of four, each paying a forward pass.
    plan_batch_max_wait_ms: float = Field(default=5.0, ge=0, le=1000)
    plan_batching: bool = Field(
        default=True, description="False = one forward pass per request (the naive baseline)"
    )
    plan_inline_lone: bool = Field(
        default=True,
        description="a request alone plans on the event loop, without the forward thread's "
        "hand-off (app.batching)",
    )
    plan_batch_limit: int = Field(default=1000, ge=1, description="items per POST /plan/batch")
    # One: on a 2-core machine the event loop needs the other core, and under load two
    # intra-op threads made a forward pass 8x costlier (docs/benchmarks.md).
    plan_torch_threads: int = Field(
        default=1, ge=1, le=256, description="torch intra-op threads of a /plan forward pass"
    )
    # None = one fewer than the machine's cores, at most 4: the service's own process plans
    # too, and reads the requests (app.plan_workers).
    plan_workers: int | None = Field(
        default=None,
        ge=0,
        le=64,
        description="planner processes that plan a large POST /plan/batch beside the service "
        "(0: none; unset: one fewer than the cores, at most 4)",
    )
    # None = required (`aogplan serve --demo` passes False: the demo's /plan is open).
    plan_requires_key: bool | None = None

    # Reverse proxies in front of the service (the Docker setup's): their X-Forwarded-For gives
    # the client's address (login throttling is per client) and X-Forwarded-Proto whether it
    # came over HTTPS (Secure cookies, HSTS). Empty: the connection's own address is the
    # client's and no forwarded header is believed.
    trusted_proxies: str = Field(
        default="",
        description="comma-separated addresses or networks (CIDR) of trusted reverse proxies",
    )

    # How long a process trusts a valid API key or session cookie it has read from the
    # database (app/security/credential_cache.py): the bound on how late a revocation made by
    # another process takes effect here. 0 reads the database on every request.
    auth_cache_seconds: float = Field(
        default=1.0, ge=0, le=60, description="seconds a process trusts a checked credential"
    )

    # The job queue (docs/service.md).
    worker_in_process: bool = Field(default=True, description="the service runs one worker")
    # On for `aogplan serve --demo` only: a server that trains by itself is a surprise anywhere
    # else (and would make every test server start a pipeline).
    auto_pipeline: bool = Field(
        default=False, description="enqueue the pipeline on the first start of an empty registry"
    )
    job_lease_seconds: float = Field(default=30.0, gt=0)
    job_heartbeat_seconds: float = Field(default=5.0, gt=0)
    job_max_attempts: int = Field(default=3, ge=1)
    job_poll_seconds: float = Field(default=1.0, gt=0)
    # Tests that watch a job's progress from outside (a browser polling once a second) need
    # epochs that last long enough to be seen whatever the machine's speed.
    job_min_epoch_seconds: float = Field(
        default=0.0, ge=0, le=10, description="test only: the least wall time of one epoch"
    )

    # The model registry.
    model_poll_seconds: float = Field(
        default=2.0, ge=0, description="how often a serving process looks for a new active model"
    )

    # The shared artifact store (app/storage/blobs.py).
    blob_grace_seconds: float = Field(
        default=3600.0,
        ge=0,
        description="how long unreferenced checkpoint/image bytes stay before they are deleted",
    )

    @field_validator("data_dir")
    @classmethod
    def _absolute_data_dir(cls, value: Path) -> Path:
        # Resolved once so that a worker started from another directory finds the same files.
        return value.expanduser().resolve()

    @field_validator("trusted_proxies")
    @classmethod
    def _proxy_networks(cls, value: str) -> str:
        entries = [item.strip() for item in value.split(",") if item.strip()]
        for entry in entries:
            try:
                ipaddress.ip_network(entry, strict=False)
            except ValueError:
                raise ValueError(
                    f"trusted_proxies: {entry!r} is not an IP address or network such as "
                    "10.0.0.5 or 172.16.0.0/12"
                ) from None
        return ",".join(entries)

    @model_validator(mode="after")
    def _derived(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{self.data_dir / 'aogplan.db'}"
        if self.plan_requires_key is None:
            self.plan_requires_key = True
        if self.plan_workers is None:
            cores = (
                len(os.sched_getaffinity(0))
                if hasattr(os, "sched_getaffinity")
                else os.cpu_count() or 1
            )
            self.plan_workers = min(4, max(0, cores - 1))
        if self.environment == "production":
            check_production_secret(self.secret_key)
        if self.job_min_epoch_seconds and self.environment != "test":
            raise ValueError(
                f"job_min_epoch_seconds ({self.job_min_epoch_seconds}) slows every training "
                f"job down and is allowed only with environment=test, not {self.environment!r}"
            )
        if self.job_heartbeat_seconds >= self.job_lease_seconds:
            raise ValueError(
                f"job_heartbeat_seconds ({self.job_heartbeat_seconds}) must be shorter than "
                f"job_lease_seconds ({self.job_lease_seconds}), or every lease would expire"
            )
        return self

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")

    @property
    def images_dir(self) -> Path:
        return self.data_dir / "images"

    @property
    def models_dir(self) -> Path:
        return self.data_dir / "models"

    @property
    def benchmark_dir(self) -> Path:
        return self.data_dir / "benchmark"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings, read from the environment once."""
    return Settings()
