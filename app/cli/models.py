"""`aogplan models list [KIND]`, `models activate KIND VERSION`, `models rollback KIND`.

Kinds: aog_lstm (the AOG-LSTM that labels the pool) and action_lstm (the planner behind
POST /plan). A running service picks up a newly activated version within
AOGPLAN_MODEL_POLL_SECONDS, without a restart.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.cli.jobs import print_table, service_context
from app.registry import activate, list_versions, roll_back
from app.storage.errors import Conflict, NotFound
from ml.models import SERVED_KINDS as KINDS

# Metrics worth a column, in this order, where a version has them.
HEADLINE = ("sequence_accuracy", "action_accuracy", "success_rate", "valid_parse_rate", "accuracy")


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("models", help="the model registry", description=__doc__)
    commands = parser.add_subparsers(dest="models_command", metavar="SUBCOMMAND", required=True)
    listing = commands.add_parser("list", help="every version, newest first")
    listing.add_argument("kind", nargs="?", choices=KINDS)
    listing.set_defaults(func=list_models)
    activate = commands.add_parser("activate", help="make a version the active one")
    activate.add_argument("kind", choices=KINDS)
    activate.add_argument("version", type=int)
    activate.set_defaults(func=activate_model)
    rollback = commands.add_parser("rollback", help="re-activate the previously active version")
    rollback.add_argument("kind", choices=KINDS)
    rollback.set_defaults(func=rollback_model)


def _metrics_text(metrics: dict[str, Any]) -> str:
    parts = []
    for split, values in metrics.items():
        if not isinstance(values, dict):
            continue
        for name in HEADLINE:
            if isinstance(values.get(name), int | float):
                parts.append(f"{split} {name} {values[name]:.3f}")
                break
    return "; ".join(parts) or "-"


def list_models(args: argparse.Namespace) -> int:

    _, database = service_context()
    with database.transaction(readonly=True) as session:
        rows = [
            (
                v.kind,
                str(v.version),
                "*" if v.active else "",
                v.created_at.strftime("%Y-%m-%d %H:%M:%S"),
                str(v.job_id or "-"),
                _metrics_text(v.metrics),
            )
            for v in list_versions(session, args.kind)
        ]
    print_table(("kind", "version", "active", "created (UTC)", "job", "metrics"), rows)
    return 0


def activate_model(args: argparse.Namespace) -> int:

    return _change(lambda session, settings: activate(session, settings, args.kind, args.version))


def rollback_model(args: argparse.Namespace) -> int:

    return _change(lambda session, settings: roll_back(session, settings, args.kind))


def _change(action: Any) -> int:

    settings, database = service_context()
    try:
        with database.transaction() as session:
            version = action(session, settings)
            text = f"{version.kind} v{version.version} is active"
    except (NotFound, Conflict) as exc:
        print(f"aogplan models: {exc}", file=sys.stderr)
        return 1
    print(text)
    return 0
