"""Alembic environment: the target metadata is app.models; the URL comes from the settings.

Called programmatically by app.migrate (which may hand over an open connection) or by the
`alembic` command with migrations/alembic.ini.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection, text

from app.models import Base

config = context.config
target_metadata = Base.metadata


def _run(connection: Connection) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        # SQLite cannot ALTER most things: batch mode rebuilds the table instead.
        render_as_batch=connection.dialect.name == "sqlite",
        compare_type=True,
    )
    with context.begin_transaction():
        if connection.dialect.name == "postgresql":
            # Several processes migrate on start; the first holds this lock, the others wait
            # and then find nothing left to do.
            connection.execute(text("SELECT pg_advisory_xact_lock(7234001)"))
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    from app.db import make_engine

    url = config.get_main_option("sqlalchemy.url")
    if not url:
        from app.config import get_settings

        url = get_settings().database_url
    engine = make_engine(url)
    with engine.connect() as connection:
        _run(connection)
    engine.dispose()


if context.is_offline_mode():
    raise SystemExit("offline (SQL script) migrations are not supported; run against a database")
run_migrations_online()
