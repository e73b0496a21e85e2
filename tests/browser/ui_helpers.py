"""What the page tests share: a signed-in session cookie, and small seeded data.

Signing in goes through the security layer's own functions (a user row, a login session, the
HMAC-signed cookie), so the tests do not depend on the login form's markup.
"""

from __future__ import annotations

from typing import Any

from app.config import Settings
from app.db import get_database
from app.security import accounts, tokens
from app.security.enforce import SESSION_COOKIE
from app.security.secret import session_secret

PASSWORD = "a long test password 123"


def session_cookie(settings: Settings, username: str = "ui-admin", role: str = "admin") -> dict:
    """A live session for a (new or existing) user; returns {name, value} of its cookie."""
    database = get_database(settings)
    with database.transaction() as session:
        user = accounts.get_user(session, username)
        if user is None:
            user = accounts.create_user(session, username, PASSWORD, role)
            session.flush()
        token = accounts.start_session(session, user, "127.0.0.1")
    return {"name": SESSION_COOKIE, "value": tokens.sign_session(session_secret(settings), token)}


def seed_small(settings: Settings, *, per_task: int = 2) -> dict[str, Any]:
    """A few annotated scenes per task of four seen tasks, plus pool scenes (seeded)."""
    from factories import make_dataset

    from app.storage.domain import current_domain

    database = get_database(settings)
    with database.transaction() as session:
        domain = current_domain(session)
        make_dataset(session, domain, per_task=per_task, val_per_task=1, pool_per_task=2)
    return {"per_task": per_task}
