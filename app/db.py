"""The database engine and sessions, for SQLite (the embedded default) and PostgreSQL.

SQLite is made safe for a web process and a worker writing at once:
- WAL journal, so readers never block the writer and the writer never blocks readers;
- a busy timeout, so a writer waits for the lock instead of failing;
- every transaction of a write session starts with `BEGIN IMMEDIATE`: it takes the write lock
  up front. A deferred transaction that reads and then writes can fail with "database is
  locked" *without waiting* (SQLite cannot upgrade a stale read snapshot), whatever the busy
  timeout; taking the lock first removes that case.
- read-only sessions (`db.session(readonly=True)`) begin deferred and never wait on writers.

PostgreSQL (psycopg 3) runs with its defaults (READ COMMITTED); the queue locks rows itself.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings, get_settings

READONLY_OPTION = "aogplan_readonly"


def _configure_sqlite(engine: Engine, busy_timeout_ms: int) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection, _record) -> None:  # type: ignore[no-untyped-def]
        # Hand transaction control to the "begin" hook below (pysqlite's own is wrong).
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.execute("PRAGMA foreign_keys=ON")
        # NORMAL is durable across application crashes in WAL mode (only an OS crash can lose
        # the last commits), and much faster than FULL.
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection) -> None:  # type: ignore[no-untyped-def]
        if connection.get_execution_options().get(READONLY_OPTION):
            connection.exec_driver_sql("BEGIN")
        else:
            connection.exec_driver_sql("BEGIN IMMEDIATE")


def make_engine(url: str, *, busy_timeout_ms: int = 30_000) -> Engine:
    """An engine for `url` with the pragmas and begin behaviour described above."""
    parsed = make_url(url)
    if parsed.get_backend_name() == "sqlite":
        database = parsed.database or ""
        if database and database != ":memory:":
            Path(database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(
            url,
            # Python's own wait comes on top of busy_timeout; both in seconds/ms.
            connect_args={"check_same_thread": False, "timeout": busy_timeout_ms / 1000},
        )
        _configure_sqlite(engine, busy_timeout_ms)
        return engine
    if parsed.get_backend_name() == "postgresql":
        return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=10)
    raise ValueError(
        f"database_url {parsed.render_as_string(hide_password=True)!r}: unsupported backend "
        f"{parsed.get_backend_name()!r}; use sqlite:///PATH or postgresql+psycopg://..."
    )


class Database:
    """An engine plus its two session factories (write: BEGIN IMMEDIATE; read-only)."""

    def __init__(self, url: str, *, busy_timeout_ms: int = 30_000) -> None:
        self.url = url
        self.engine = make_engine(url, busy_timeout_ms=busy_timeout_ms)
        self.is_sqlite = self.engine.dialect.name == "sqlite"
        # Read-only connections begin with a plain BEGIN (never SQLite's write lock).
        self.read_engine = self.engine.execution_options(**{READONLY_OPTION: True})
        self._write = sessionmaker(self.engine, expire_on_commit=False)
        self._read = sessionmaker(self.read_engine, expire_on_commit=False)

    def session(self, *, readonly: bool = False) -> Session:
        """A new session; the caller commits or rolls back and closes it."""
        return (self._read if readonly else self._write)()

    @contextmanager
    def transaction(self, *, readonly: bool = False) -> Iterator[Session]:
        """A session whose transaction commits on success and rolls back on any error."""
        session = self.session(readonly=readonly)
        try:
            yield session
            if not readonly:
                session.commit()
            # A read-only transaction ends in close(), which rolls back without expiring the
            # objects read, so they stay usable (detached) after the block.
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()

    def dispose(self) -> None:
        self.engine.dispose()


_databases: dict[str, Database] = {}
_lock = threading.Lock()


def get_database(settings: Settings | None = None) -> Database:
    """The process-wide Database for `settings.database_url` (one engine per URL)."""
    settings = settings or get_settings()
    with _lock:
        database = _databases.get(settings.database_url)
        if database is None:
            database = Database(
                settings.database_url, busy_timeout_ms=settings.sqlite_busy_timeout_ms
            )
            _databases[settings.database_url] = database
        return database


def _alembic_config(database: Database):  # type: ignore[no-untyped-def]
    # Alembic is imported inside these functions: it takes about as long to import as
    # SQLAlchemy, and only migrating needs it.
    from alembic.config import Config

    from app.resources import MIGRATIONS_DIR

    config = Config(str(MIGRATIONS_DIR / "alembic.ini"))
    config.set_main_option("sqlalchemy.url", database.url.replace("%", "%%"))
    return config


def upgrade(database: Database, revision: str = "head") -> None:
    """Migrate the schema up to `revision` (Alembic); what the service does on start."""
    from alembic import command  # deferred: see _alembic_config

    config = _alembic_config(database)
    with database.engine.connect() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, revision)
        connection.commit()


def downgrade(database: Database, revision: str = "base") -> None:
    """Migrate the schema down to `revision` ("base" drops every table)."""
    from alembic import command  # deferred: see _alembic_config

    config = _alembic_config(database)
    with database.engine.connect() as connection:
        config.attributes["connection"] = connection
        command.downgrade(config, revision)
        connection.commit()


def current_revision(database: Database) -> str | None:
    """The schema revision the database is at (None: never migrated)."""
    from alembic.migration import MigrationContext  # deferred: see _alembic_config

    with database.engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def head_revision() -> str:
    """The newest revision in migrations/versions."""
    from alembic.script import ScriptDirectory  # deferred: see _alembic_config

    config = _alembic_config(Database("sqlite://"))
    head = ScriptDirectory.from_config(config).get_current_head()
    assert head is not None, "migrations/versions holds no revision"
    return head
