"""Shared fixtures. Storage and job tests take `db_url`, which runs them on a fresh SQLite file
and, when AOGPLAN_TEST_POSTGRES_URL is set (`source scripts/pg-throwaway.sh start`), on a
fresh PostgreSQL database too. In CI (CI=true) a missing PostgreSQL fails instead of skipping.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
import sqlalchemy as sa
from factories import make_dataset
from hypothesis import settings as hypothesis_settings
from sqlalchemy.engine import make_url

from app.config import Settings
from app.db import Database, upgrade

POSTGRES_ENV = "AOGPLAN_TEST_POSTGRES_URL"

# Property tests draw the same examples on every run (derived from each test's name), so that
# a run passes or fails by the code, not by the draw; HYPOTHESIS_PROFILE=explore draws anew
# each run (and keeps failures in .hypothesis/) to look for counterexamples on purpose.
hypothesis_settings.register_profile("deterministic", derandomize=True, database=None)
hypothesis_settings.register_profile("explore")
hypothesis_settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


def _postgres_admin_url() -> str:
    url = os.environ.get(POSTGRES_ENV)
    if not url:
        message = f"{POSTGRES_ENV} is not set (source scripts/pg-throwaway.sh start)"
        if os.environ.get("CI") == "true":
            pytest.fail(f"PostgreSQL tests are required in CI: {message}")
        pytest.skip(message)
    return url


@pytest.fixture(scope="session")
def _postgres_schemas() -> Iterator[list[str]]:
    """Schemas made for this session, dropped at its end.

    A fresh schema (named in the URL's search_path) per test rather than a fresh database:
    dropping a database forces a checkpoint and costs about half a second; a schema, nothing.
    """
    made: list[str] = []
    yield made
    if made:
        engine = sa.create_engine(os.environ[POSTGRES_ENV])
        with engine.begin() as conn:
            for name in made:
                conn.execute(sa.text(f'DROP SCHEMA IF EXISTS "{name}" CASCADE'))
        engine.dispose()


@pytest.fixture(params=["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def db_url(request: pytest.FixtureRequest, tmp_path: Path, _postgres_schemas: list[str]) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'test.db'}"
    admin = _postgres_admin_url()
    name = f"aogplan_test_{uuid.uuid4().hex[:12]}"
    engine = sa.create_engine(admin)
    with engine.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{name}"'))
    engine.dispose()
    _postgres_schemas.append(name)
    url = make_url(admin).update_query_dict({"options": f"-csearch_path={name}"})
    return url.render_as_string(hide_password=False)


@pytest.fixture
def settings(db_url: str, tmp_path: Path) -> Settings:
    """Settings of a throwaway service: its own data dir and database, short job leases."""
    return Settings(
        environment="test",
        data_dir=tmp_path / "var",
        database_url=db_url,
        job_lease_seconds=3.0,
        job_heartbeat_seconds=0.5,
        job_poll_seconds=0.1,
        model_poll_seconds=0,
        worker_in_process=False,
    )


@pytest.fixture
def database(settings: Settings) -> Iterator[Database]:
    """A migrated, empty database."""
    db = Database(settings.database_url)
    upgrade(db)
    yield db
    db.dispose()


@pytest.fixture
def domain(database: Database):  # type: ignore[no-untyped-def]
    """The household domain, installed in the database."""
    from app.storage.domain import install_domain
    from ml.domain.folder import load_domain_with_sources
    from ml.household import DOMAIN_DIR, load_household

    with database.transaction() as session:
        install_domain(session, *load_domain_with_sources(DOMAIN_DIR))
    return load_household()


@pytest.fixture
def dataset(database: Database, domain) -> Database:  # type: ignore[no-untyped-def]
    """The database with a small annotated data set (tests/factories.py)."""
    with database.transaction() as session:
        make_dataset(session, domain)
    return database
