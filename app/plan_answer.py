"""A plan as POST /plan answers it: `ml.planner.PlanResult` to PlanResponse's shape.

Built as plain dicts (tests hold them to PlanResponse) by the service's own forward pass and by
its planner processes (app.plan_workers) alike, so both answer a request the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def plan_answers(results: Sequence[Any], decoder: str, model: dict[str, Any]) -> list[dict]:
    """One answer per result; `model` is the {"kind", "version"} that planned them."""
    return [
        {
            "task": result.task,
            "feasible": bool(result.feasible),
            "plan": [
                {"action": step.action, "object": step.object, "p": float(p)}
                for step, p in result.steps
            ],
            "valid_parse": bool(result.valid_parse),
            "decoder": decoder,
            "model": model,
        }
        for result in results
    ]
