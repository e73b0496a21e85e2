"""Errors the storage layer raises; the API maps them to 404 / 409 / 422, the CLI to a line.

- `NotFound`: no row with that id or name (404).
- `Conflict`: the write does not fit the row's current state - a stale `version`, a job that
  already ended; `current` carries that state as JSON so the client can show what changed (409).
- `InvalidInput`: a value a user can fix; `path` names the field as `a.b[2].c`, `allowed`
  the closed set where there is one (422). The domain's own SceneError / ChoiceError /
  PlanError pass through unchanged: they are ValueErrors that already name the field.
"""

from __future__ import annotations

from typing import Any


class NotFound(LookupError):
    def __init__(self, entity: str, key: Any) -> None:
        super().__init__(f"no {entity} {key!r}" if isinstance(key, str) else f"no {entity} {key}")
        self.entity, self.key = entity, key


class Conflict(Exception):
    def __init__(self, message: str, current: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.current = current or {}


class InvalidInput(ValueError):
    def __init__(self, path: str, problem: str, allowed: list[str] | None = None) -> None:
        self.path, self.problem, self.allowed = path, problem, allowed
        super().__init__(f"{path}: {problem}" if path else problem)
