"""What the /api/domain and /api/tasks routes share: how domain problems are answered, and
how a stored change reaches the running service."""

from __future__ import annotations

from typing import Any

from fastapi import Request

from app.errors import ApiError
from app.storage import domain as stored
from ml.domain.validate import Problem


def problems_error(problems: list[Problem], what: str) -> ApiError:
    """A 422 listing every problem; `fields` carry line and column for an editor to mark."""
    first = problems[0]
    message = f"{what}: {first}" + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")
    fields = [
        {"loc": ["body", p.file or what], "msg": p.message, "line": p.line, "column": p.column}
        for p in problems
    ]
    return ApiError(
        422, message, fields=fields, detail={"problems": [p.to_dict() for p in problems]}
    )


def apply_domain(request: Request, session: Any) -> None:
    """The running service validates requests against the domain just stored; models
    trained on it load as they are activated (older ones serve until then)."""
    domain = stored.current_domain(session)
    request.app.state.domain = domain
    models = getattr(request.app.state, "models", None)
    if models is not None:
        models.domain = domain
    planner = getattr(request.app.state, "planner", None)
    if planner is not None:
        planner.domain = domain  # /plan still encodes with the loaded models' own domain
