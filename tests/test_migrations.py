"""Alembic: the revisions build exactly the tables of app.models, and go down and up again."""

from __future__ import annotations

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext

from app.db import Database, current_revision, downgrade, head_revision, upgrade
from app.models import Base


def _tables(db: Database) -> set[str]:
    return set(sa.inspect(db.engine).get_table_names()) - {"alembic_version"}


def test_upgrade_downgrade_upgrade_on_a_fresh_database(db_url):
    db = Database(db_url)
    assert current_revision(db) is None
    upgrade(db)
    assert current_revision(db) == head_revision()
    assert _tables(db) == set(Base.metadata.tables)
    downgrade(db, "base")
    assert current_revision(db) is None
    assert _tables(db) == set()
    upgrade(db)
    assert current_revision(db) == head_revision()
    assert _tables(db) == set(Base.metadata.tables)
    db.dispose()


def test_models_and_migrations_agree(db_url):
    """A change to app/models.py without a revision fails here."""
    db = Database(db_url)
    upgrade(db)
    with db.engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    assert diff == []
    db.dispose()


def test_upgrade_is_idempotent(db_url):
    db = Database(db_url)
    upgrade(db)
    upgrade(db)  # what every service start does
    assert current_revision(db) == head_revision()
    db.dispose()
