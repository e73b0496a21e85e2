"""Errors a user can cause with a domain file, a scene, a choice list or a plan.

Each is a ValueError whose message names the bad value and, where there is a closed set,
the allowed ones, so the CLI and the API can show it as it is.
"""

from __future__ import annotations


class DomainError(ValueError):
    """A domain or AOG file that does not validate: names the file, the node path, the problem."""

    def __init__(
        self, problem: str, *, file: str = "", path: str = "", line: int = 0, column: int = 0
    ) -> None:
        self.file, self.path, self.problem = file, path, problem
        self.line, self.column = line, column  # 1-based where known, 0 where not
        where = ": ".join(p for p in (file, path) if p)
        super().__init__(f"{where}: {problem}" if where else problem)


class SceneError(ValueError):
    """A scene that does not validate; `path` is the field, e.g. `objects[2].attributes.content`."""

    def __init__(self, path: str, problem: str, allowed: list[str] | None = None) -> None:
        self.path, self.problem, self.allowed = path, problem, allowed
        super().__init__(f"{path}: {problem}" if path else problem)


class ChoiceError(ValueError):
    """A choice list that is not a (prefix of a) parse of the task's AOG."""


class PlanError(ValueError):
    """A plan that is not the plan of any parse of the task's AOG."""
