"""`aogplan keys create --scope plan|api [--name N] | list | revoke ID`.

`create` prints the new key once, on standard output alone (so `KEY=$(aogplan keys create
--scope plan)` works); the database keeps only its sha256. Send it as
`Authorization: Bearer <key>`. Scope `plan`: POST /plan and /plan/batch; `api`: the REST API.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from app.config import get_settings
from app.db import get_database, upgrade
from app.models import SCOPES
from app.security import accounts


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "keys",
        help="API keys for programs (POST /plan, the REST API)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="keys_command", metavar="SUBCOMMAND", required=True)
    create = commands.add_parser("create", help="create a key and print it (shown once)")
    create.add_argument("--scope", required=True, choices=SCOPES)
    create.add_argument("--name", default="", help="what the key is for, e.g. 'kitchen robot'")
    create.set_defaults(func=run_create)
    listing = commands.add_parser("list", help="list keys (prefixes only)")
    listing.set_defaults(func=run_list)
    revoke = commands.add_parser("revoke", help="revoke a key by its id (see: keys list)")
    revoke.add_argument("key_id", type=int)
    revoke.set_defaults(func=run_revoke)


def _database():  # type: ignore[no-untyped-def]

    database = get_database(get_settings())
    upgrade(database)
    return database


def run_create(args: argparse.Namespace) -> int:

    with _database().transaction() as session:
        key, raw = accounts.create_api_key(session, args.scope, args.name, created_by="cli")
        key_id = key.id
    print(raw)
    print(
        f"key {key_id} (scope {args.scope}) created; it is shown only now. "
        "Send it as 'Authorization: Bearer <key>'.",
        file=sys.stderr,
    )
    return 0


def run_list(args: argparse.Namespace) -> int:

    with _database().transaction(readonly=True) as session:
        keys = accounts.list_api_keys(session)
        if not keys:
            print("no API keys (create one with: aogplan keys create --scope plan)")
        for key in keys:
            state = f"revoked {key.revoked_at:%Y-%m-%d %H:%M}" if key.revoked_at else "active"
            print(f"{key.id:>4}  {key.prefix}…  {key.scope:<5} {state:<24} {key.name}")
    return 0


def run_revoke(args: argparse.Namespace) -> int:

    with _database().transaction() as session:
        try:
            key = accounts.revoke_api_key(session, args.key_id)
        except LookupError as exc:
            raise ValueError(f"{exc} (see: aogplan keys list)") from None
        print(f"key {key.id} ({key.prefix}…) revoked")
    return 0
