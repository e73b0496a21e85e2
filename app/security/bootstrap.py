"""The first admin, without any default password anywhere.

Three ways, in the order a deployment meets them:
- `aogplan users create-admin` (prompts, or `--password-stdin`);
- `AOGPLAN_ADMIN_PASSWORD` (and optionally `AOGPLAN_ADMIN_USERNAME`), read on a start that finds
  no users at all, and ignored once anyone exists (so changing the variable later changes
  nothing, and removing it after the first start is safe);
- `aogplan serve --demo` on a database without users: an admin with a random password, printed
  once on the console.
"""

from __future__ import annotations

import logging
import secrets

from sqlalchemy import func, select

from app.config import Settings
from app.db import Database, get_database, upgrade
from app.models import User
from app.security import accounts

log = logging.getLogger("app.security")


def user_count(database: Database) -> int:
    with database.transaction(readonly=True) as session:
        return session.scalar(select(func.count()).select_from(User)) or 0


def ensure_first_admin(database: Database, settings: Settings) -> str | None:
    """Create the admin from the settings when no user exists; returns its name if created."""
    if settings.admin_password is None or user_count(database) > 0:
        return None
    with database.transaction() as session:
        if session.scalar(select(func.count()).select_from(User)):
            return None  # another process created someone meanwhile
        user = accounts.create_user(
            session, settings.admin_username, settings.admin_password.get_secret_value(), "admin"
        )
        name = user.username
    log.warning("created the first admin %r from AOGPLAN_ADMIN_PASSWORD", name)
    return name


def demo_admin(database: Database) -> tuple[str, str] | None:
    """For the demo: an admin with a random password when nobody exists; (name, password)."""
    if user_count(database) > 0:
        return None
    password = secrets.token_urlsafe(12)
    with database.transaction() as session:
        accounts.create_user(session, "admin", password, "admin")
    return "admin", password


def login_notice(settings: Settings, base_url: str, *, demo: bool) -> str:
    """What `aogplan serve` prints about signing in (the demo makes its admin here)."""

    database = get_database(settings)
    upgrade(database)
    created = demo_admin(database) if demo else None
    if created is not None:
        name, password = created
        return (
            f"aogplan: demo admin created; sign in at {base_url}/login as {name!r} with "
            f"password {password!r} (shown once; change it: aogplan users set-password {name})"
        )
    if user_count(database) == 0 and settings.admin_password is None:
        return "aogplan: no users yet; create the first admin with: aogplan users create-admin"
    return f"aogplan: sign in at {base_url}/login (add people at {base_url}/admin)"
