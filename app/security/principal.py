"""Who is calling: the name and role a handler sees (app.security.enforce.Caller adds how)."""

from __future__ import annotations


class Principal:
    """Who is calling (app.security.enforce.Caller adds how: session, API key, anonymous)."""

    def __init__(self, name: str = "anonymous", role: str | None = None) -> None:
        self.name, self.role = name, role

    def __repr__(self) -> str:
        return f"Principal({self.name!r}, role={self.role!r})"
