"""`aogplan db upgrade [REVISION]` / `downgrade REVISION` / `current` / `migrate-artifacts`.

Migrates the database named by AOGPLAN_DATABASE_URL (default: the SQLite file in the data
directory) with the Alembic revisions in migrations/. The service upgrades on start by itself.
`migrate-artifacts` moves the checkpoints and scene images of this machine's data directory
into the shared store in the database (idempotent; it reports what it moved).
"""

from __future__ import annotations

import argparse
from typing import Any

from sqlalchemy.engine import make_url

from app.config import get_settings
from app.db import current_revision, downgrade, get_database, head_revision, upgrade
from app.storage.artifact_migration import migrate_artifacts


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("db", help="migrate the database schema", description=__doc__)
    commands = parser.add_subparsers(dest="db_command", metavar="SUBCOMMAND", required=True)
    up = commands.add_parser("upgrade", help="migrate up (default: to the newest revision)")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(func=run_upgrade)
    down = commands.add_parser("downgrade", help="migrate down to REVISION ('base' drops all)")
    down.add_argument("revision", help="a revision id, -1 for one step, or base")
    down.set_defaults(func=run_downgrade)
    current = commands.add_parser("current", help="print the revision the database is at")
    current.set_defaults(func=run_current)
    artifacts = commands.add_parser(
        "migrate-artifacts",
        help="move local checkpoints and scene images into the shared store (idempotent)",
    )
    artifacts.set_defaults(func=run_migrate_artifacts)


def _database():  # type: ignore[no-untyped-def]

    return get_database(get_settings())


def run_upgrade(args: argparse.Namespace) -> int:

    database = _database()
    upgrade(database, args.revision)
    print(f"database at revision {current_revision(database)} ({_where(database)})")
    return 0


def run_downgrade(args: argparse.Namespace) -> int:

    database = _database()
    downgrade(database, args.revision)
    print(f"database at revision {current_revision(database) or 'base'} ({_where(database)})")
    return 0


def run_current(args: argparse.Namespace) -> int:

    database = _database()
    current = current_revision(database)
    state = "up to date" if current == head_revision() else f"newest is {head_revision()}"
    print(f"{current or 'base (empty)'} - {state} ({_where(database)})")
    return 0


def run_migrate_artifacts(args: argparse.Namespace) -> int:

    settings = get_settings()
    database = _database()
    if settings.migrate_on_start:
        upgrade(database)
    report = migrate_artifacts(database, settings)
    print(f"migrate-artifacts from {settings.data_dir} into {_where(database)}:")
    for line in report.lines():
        print(line)
    return 0


def _where(database: Any) -> str:

    return make_url(database.url).render_as_string(hide_password=True)
