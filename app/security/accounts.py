"""Users, login sessions, login throttling and API keys, on a SQLAlchemy session.

Functions here never commit: the caller's transaction (`Database.transaction()`) does, so a
login attempt and its outcome are recorded together. Errors a person can cause are
ValueErrors (bad username, role, password) or `LoginRefused` with the HTTP status to answer.
"""

from __future__ import annotations

import datetime as dt
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.models import ROLES, SCOPES, ApiKey, LoginAttempt, LoginSession, User, utcnow
from app.security import passwords, tokens

if TYPE_CHECKING:
    from app.db import Database

USERNAME = re.compile(r"^[a-z0-9][a-z0-9_.@-]{0,63}$")
SESSION_LIFETIME = dt.timedelta(days=7)

# Login throttling, counted in the database (it holds across processes and restarts). Per
# (account, client): after FREE_FAILURES wrong passwords since that client's last success on
# the account, each further try must wait twice as long after the last failure as the one
# before (1 s, 2 s, 4 s, ... at most RATE_WINDOW). Per client alone, the same backoff after
# FREE_FAILURES_PER_ADDRESS failures, whatever the accounts: one machine spraying many
# accounts. Nothing locks an account for everyone: the right password from another client
# works, so nobody can lock the admin out by guessing. The client is the proxy-resolved
# address (the `trusted_proxies` setting).
RATE_WINDOW = dt.timedelta(minutes=15)
FREE_FAILURES = 5
FREE_FAILURES_PER_ADDRESS = 20


class LoginRefused(Exception):
    """A login that did not succeed: 401 (wrong credentials) or 429 (rate limited)."""

    def __init__(self, status: int, message: str, retry_after: int | None = None) -> None:
        super().__init__(message)
        self.status, self.message, self.retry_after = status, message, retry_after


# --- users ------------------------------------------------------------------------------------


def normalize_username(username: str) -> str:
    name = username.strip().lower()
    if not USERNAME.match(name):
        raise ValueError(
            f"invalid username {username[:80]!r}: 1-64 characters of a-z, 0-9 and _ . @ -, "
            "starting with a letter or digit"
        )
    return name


def check_role(role: str) -> str:
    if role not in ROLES:
        raise ValueError(f"unknown role {role!r}; allowed: {', '.join(ROLES)}")
    return role


def get_user(session: Session, username: str, *, for_update: bool = False) -> User | None:
    query = select(User).where(User.username == username.strip().lower())
    return session.scalar(query.with_for_update() if for_update else query)


def create_user(session: Session, username: str, password: str, role: str) -> User:
    """A new active user; ValueError for a taken or invalid name, a bad role or password."""
    name = normalize_username(username)
    check_role(role)
    passwords.check_password_policy(password)
    if get_user(session, name) is not None:
        raise ValueError(f"user {name!r} already exists")
    user = User(username=name, password_hash=passwords.hash_password(password), role=role)
    session.add(user)
    session.flush()
    return user


def set_password(session: Session, user: User, password: str) -> None:
    """A new password; every session of the user ends (a stolen cookie stops working)."""
    passwords.check_password_policy(password)
    user.password_hash = passwords.hash_password(password)
    user.password_changed_at = utcnow()
    session.execute(delete(LoginSession).where(LoginSession.user_id == user.id))


def set_active(session: Session, user: User, active: bool) -> None:
    """Enable or disable an account. Disabling ends its sessions and revokes the API keys it
    created: a key made by someone who may no longer sign in must not outlive them."""
    user.active = active
    if not active:
        session.execute(delete(LoginSession).where(LoginSession.user_id == user.id))
        session.execute(
            update(ApiKey)
            .where(ApiKey.created_by == user.username, ApiKey.revoked_at.is_(None))
            .values(revoked_at=utcnow())
        )


def list_users(session: Session) -> list[User]:
    return list(session.scalars(select(User).order_by(User.username)))


def count_admins(session: Session) -> int:
    """Active admins, their rows locked until the transaction ends: two admins demoting each
    other at once on PostgreSQL cannot both see the other still there."""
    query = select(User.id).where(User.role == "admin", User.active.is_(True)).with_for_update()
    return len(session.scalars(query).all())


# --- logging in -------------------------------------------------------------------------------


@dataclass(frozen=True)
class RateState:
    client_failures: int  # of this account from this client, since its last success there
    address_failures: int  # from this client, any account
    retry_after: int  # seconds until the next try is allowed (0: now)


def rate_state(session: Session, username: str, address: str, now: dt.datetime) -> RateState:
    since = now - RATE_WINDOW
    last_success = session.scalar(
        select(func.max(LoginAttempt.at)).where(
            LoginAttempt.username == username,
            LoginAttempt.address == address,
            LoginAttempt.success.is_(True),
        )
    )
    pair_since = max(since, last_success) if last_success else since
    failed = select(LoginAttempt.at).where(LoginAttempt.success.is_(False))
    pair = list(
        session.scalars(
            failed.where(
                LoginAttempt.username == username,
                LoginAttempt.address == address,
                LoginAttempt.at > pair_since,
            ).order_by(LoginAttempt.at)
        )
    )
    address_rows = list(
        session.scalars(
            failed.where(LoginAttempt.address == address, LoginAttempt.at > since).order_by(
                LoginAttempt.at
            )
        )
    )
    retry = max(
        _backoff(pair, FREE_FAILURES, now), _backoff(address_rows, FREE_FAILURES_PER_ADDRESS, now)
    )
    return RateState(len(pair), len(address_rows), retry)


def _backoff(failures: list[dt.datetime], free: int, now: dt.datetime) -> int:
    """Seconds to wait after `failures` (oldest first) when `free` of them cost nothing."""
    if len(failures) < free:
        return 0
    wait = min(2.0 ** (len(failures) - free), RATE_WINDOW.total_seconds())
    until = failures[-1] + dt.timedelta(seconds=wait)
    return _seconds_until(until, now) if until > now else 0


def _seconds_until(when: dt.datetime, now: dt.datetime) -> int:
    return max(1, int((when - now).total_seconds()) + 1)


def authenticate(
    session: Session, username: str, password: str, address: str, now: dt.datetime | None = None
) -> User:
    """The user for these credentials, or LoginRefused (401 wrong, 429 too many failures).

    The message for a wrong password and for an unknown user is the same, and both cost an
    Argon2 verification, so a login form does not tell which accounts exist.
    """
    now = now or utcnow()
    name = username.strip().lower()[:64]
    address = address[:64]
    # Sign-ins to one account take turns (its row is locked on PostgreSQL): parallel guesses
    # each see the failures before them, so none slips past the throttle.
    user = get_user(session, name, for_update=True) if USERNAME.match(name) else None
    state = rate_state(session, name, address, now)
    if state.retry_after:
        raise LoginRefused(
            429,
            f"too many failed sign-ins from here; try again in {state.retry_after} seconds",
            retry_after=state.retry_after,
        )
    ok = passwords.verify_password(user.password_hash if user else passwords.DUMMY_HASH, password)
    ok = ok and user is not None and user.active
    session.add(LoginAttempt(username=name, address=address, at=now, success=ok))
    # Old attempts are useless to the limiter; keep the table small.
    session.execute(
        delete(LoginAttempt).where(
            LoginAttempt.username == name, LoginAttempt.at < now - 4 * RATE_WINDOW
        )
    )
    if not ok or user is None:
        raise LoginRefused(401, "wrong username or password")
    if passwords.needs_rehash(user.password_hash):
        user.password_hash = passwords.hash_password(password)
    return user


def start_session(session: Session, user: User, address: str) -> str:
    """A new login session; returns the raw token (the cookie signs it, the table hashes it)."""
    token = tokens.new_token()
    now = utcnow()
    session.add(
        LoginSession(
            token_hash=tokens.digest(token),
            user_id=user.id,
            created_at=now,
            expires_at=now + SESSION_LIFETIME,
            address=address[:64],
        )
    )
    # Expired sessions of this user are dropped as new ones start.
    session.execute(
        delete(LoginSession).where(LoginSession.user_id == user.id, LoginSession.expires_at < now)
    )
    return token


def find_session(session: Session, token: str) -> LoginSession | None:
    """The live session for a raw token (not expired, its user active), else None."""
    row = session.scalar(
        select(LoginSession).where(LoginSession.token_hash == tokens.digest(token))
    )
    if row is None or row.expires_at <= utcnow() or not row.user.active:
        return None
    return row


def end_session(session: Session, token: str) -> None:
    session.execute(delete(LoginSession).where(LoginSession.token_hash == tokens.digest(token)))


# --- API keys ---------------------------------------------------------------------------------


def check_scope(scope: str) -> str:
    if scope not in SCOPES:
        raise ValueError(f"unknown scope {scope!r}; allowed: {', '.join(SCOPES)}")
    return scope


def create_api_key(
    session: Session, scope: str, name: str = "", created_by: str = ""
) -> tuple[ApiKey, str]:
    """A new key; returns the row and the raw key, which exists nowhere else after this."""
    check_scope(scope)
    if len(name) > 100:
        raise ValueError("key name too long: at most 100 characters")
    raw = tokens.new_api_key()
    key = ApiKey(
        name=name,
        prefix=raw[: len(tokens.API_KEY_PREFIX) + 6],
        key_hash=tokens.digest(raw),
        scope=scope,
        created_by=created_by[:64],
    )
    session.add(key)
    session.flush()
    return key, raw


def list_api_keys(session: Session, *, include_revoked: bool = True) -> list[ApiKey]:
    query = select(ApiKey).order_by(ApiKey.id)
    if not include_revoked:
        query = query.where(ApiKey.revoked_at.is_(None))
    return list(session.scalars(query))


def revoke_api_key(session: Session, key_id: int) -> ApiKey:
    key = session.get(ApiKey, key_id)
    if key is None:
        raise LookupError(f"no API key with id {key_id}")
    if key.revoked_at is None:
        key.revoked_at = utcnow()
    return key


def lookup_api_key(database: Database, raw: str) -> tuple[int, str, str] | None:
    """(id, prefix, scope) of the unrevoked key whose sha256 matches, else None.

    Without an ORM session: it runs on every POST /plan, where setting up a session costs more
    than the query itself. A read-only connection, like a read-only session: it never takes
    SQLite's write lock."""
    if not raw.startswith(tokens.API_KEY_PREFIX) or len(raw) > 200:
        return None
    query = select(ApiKey.id, ApiKey.prefix, ApiKey.scope).where(
        ApiKey.key_hash == tokens.digest(raw), ApiKey.revoked_at.is_(None)
    )
    with database.read_engine.connect() as connection:
        row = connection.execute(query).first()
    return None if row is None else (row[0], row[1], row[2])
