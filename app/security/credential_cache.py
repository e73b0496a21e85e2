"""A process-local cache of valid credentials, so that a request with a known API key or session
cookie is authenticated without a thread hop or a database read.

Staleness is bounded, never open-ended:
- an entry is trusted for `seconds` (the setting `auth_cache_seconds`, 1 s by default) after
  the database read that produced it began; after that the next request reads the database
  again. So a key revoked, a session ended or an account disabled by *any* process stops
  working on every process within that bound, with nothing to broadcast and no table to add;
- a change made by *this* process (any commit of an ORM session that wrote a user, an API key
  or a login session, bulk deletes included) empties the cache at once: revoking a key or
  signing out is immediate where it happened;
- a session's own expiry is checked on every hit;
- only valid credentials are cached (keyed by their sha256), so random keys cannot fill it,
  and it holds at most `max_entries` (it starts afresh when full).
"""

from __future__ import annotations

import datetime as dt
import threading
import time
from dataclasses import dataclass
from itertools import chain
from typing import Any

from sqlalchemy import event
from sqlalchemy.orm import ORMExecuteState, Session

from app.models import ApiKey, LoginSession, User

CREDENTIAL_TABLES = (ApiKey, LoginSession, User)
_CHANGED = "aogplan_credentials_changed"

# Bumped after every commit of this process that changed a credential; each cache compares.
_local_changes = 0
_changes_lock = threading.Lock()


def local_changes() -> int:
    return _local_changes


def credentials_changed() -> None:
    """Empty every cache of this process (also called by the commit hook below)."""
    global _local_changes
    with _changes_lock:
        _local_changes += 1


@dataclass(frozen=True)
class Entry:
    caller: Any  # app.security.enforce.Caller
    trusted_until: float  # time.monotonic()
    expires_at: dt.datetime | None  # a session's own end (UTC), None for a key


class CredentialCache:
    """sha256 of a credential -> the caller it proves, for at most `seconds`."""

    def __init__(self, seconds: float, max_entries: int = 10_000) -> None:
        self.seconds, self.max_entries = seconds, max_entries
        self._entries: dict[str, Entry] = {}
        self._seen_changes = local_changes()

    def get(self, digest: str) -> Any | None:
        """The cached caller, or None when the database must be asked."""
        if self._seen_changes != _local_changes:
            self.clear()
            return None
        entry = self._entries.get(digest)
        if entry is None:
            return None
        if time.monotonic() >= entry.trusted_until or (
            entry.expires_at is not None and entry.expires_at <= dt.datetime.now(dt.UTC)
        ):
            self._entries.pop(digest, None)
            return None
        return entry.caller

    def put(
        self,
        digest: str,
        caller: Any,
        read_started: float,
        changes_before: int,
        expires_at: dt.datetime | None = None,
    ) -> None:
        """Remember `caller`, read from the database in a read begun at `read_started`
        (time.monotonic()), when this process's change count was `changes_before`."""
        if self.seconds <= 0 or changes_before != _local_changes:
            return  # disabled, or a local change raced the read: it may be stale already
        if len(self._entries) >= self.max_entries:
            self._entries.clear()
        self._entries[digest] = Entry(caller, read_started + self.seconds, expires_at)

    def clear(self) -> None:
        self._seen_changes = _local_changes
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


@event.listens_for(Session, "before_flush")
def _note_changed_rows(session: Session, _context: Any, _instances: Any) -> None:
    rows = chain(session.new, session.dirty, session.deleted)
    if any(isinstance(row, CREDENTIAL_TABLES) for row in rows):
        session.info[_CHANGED] = True


@event.listens_for(Session, "do_orm_execute")
def _note_bulk_changes(state: ORMExecuteState) -> None:
    if not (state.is_update or state.is_delete):
        return
    mapper = state.bind_mapper
    if mapper is not None and issubclass(mapper.class_, CREDENTIAL_TABLES):
        state.session.info[_CHANGED] = True


@event.listens_for(Session, "after_commit")
def _empty_caches_after_commit(session: Session) -> None:
    if session.info.pop(_CHANGED, False):
        credentials_changed()


@event.listens_for(Session, "after_rollback")
def _forget_rolled_back(session: Session) -> None:
    session.info.pop(_CHANGED, None)
