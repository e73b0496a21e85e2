"""`aogplan users create-admin | create | list | set-password | disable | enable`.

Passwords are never arguments (they would land in the shell history and in `ps`): they are
prompted for twice, or read from standard input with `--password-stdin` (one line), e.g.
`printf '%s\\n' "$PW" | aogplan users create --role annotator ada --password-stdin`.
"""

from __future__ import annotations

import argparse
import getpass
import sys
from typing import Any

from app.config import get_settings
from app.db import get_database, upgrade
from app.models import ROLES
from app.security import accounts


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "users",
        help="accounts for the browser UI (admin, annotator, reviewer)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="users_command", metavar="SUBCOMMAND", required=True)

    admin = commands.add_parser("create-admin", help="create an admin (the first one, typically)")
    admin.add_argument("username", nargs="?", default="admin", help="default: admin")
    _password_option(admin)
    admin.set_defaults(func=run_create, role="admin")

    create = commands.add_parser("create", help="create a user with a role")
    create.add_argument("username")
    create.add_argument("--role", required=True, choices=ROLES)
    _password_option(create)
    create.set_defaults(func=run_create)

    listing = commands.add_parser("list", help="list the users")
    listing.set_defaults(func=run_list)

    password = commands.add_parser("set-password", help="set a new password (ends its sessions)")
    password.add_argument("username")
    _password_option(password)
    password.set_defaults(func=run_set_password)

    for name, active in (("disable", False), ("enable", True)):
        toggle = commands.add_parser(name, help=f"{name} sign-in for a user")
        toggle.add_argument("username")
        toggle.set_defaults(func=run_set_active, active=active)


def _password_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--password-stdin", action="store_true", help="read the password from standard input"
    )


def read_password(args: argparse.Namespace) -> str:
    """The new password: one line of stdin, or typed twice at a prompt."""
    if args.password_stdin:
        password = sys.stdin.readline().rstrip("\r\n")
        if not password:
            raise ValueError("no password on standard input")
        return password
    if not sys.stdin.isatty():
        raise ValueError("no terminal to prompt for a password; use --password-stdin")
    first = getpass.getpass("New password: ")
    if first != getpass.getpass("Again: "):
        raise ValueError("the two passwords differ")
    return first


def _database():  # type: ignore[no-untyped-def]

    database = get_database(get_settings())
    upgrade(database)  # the users table exists before the service ever started
    return database


def run_create(args: argparse.Namespace) -> int:

    password = read_password(args)
    with _database().transaction() as session:
        user = accounts.create_user(session, args.username, password, args.role)
        print(f"created {user.role} {user.username!r}; sign in at /login")
    return 0


def run_list(args: argparse.Namespace) -> int:

    with _database().transaction(readonly=True) as session:
        users = accounts.list_users(session)
        if not users:
            print("no users yet (create the first with: aogplan users create-admin)")
        for user in users:
            state = "active" if user.active else "disabled"
            print(f"{user.username:<24} {user.role:<10} {state}")
    return 0


def _get(session: Any, username: str) -> Any:

    user = accounts.get_user(session, username)
    if user is None:
        raise ValueError(f"no user {username!r} (see: aogplan users list)")
    return user


def run_set_password(args: argparse.Namespace) -> int:

    password = read_password(args)
    with _database().transaction() as session:
        user = _get(session, args.username)
        accounts.set_password(session, user, password)
        print(f"new password set for {user.username!r}; its sessions have ended")
    return 0


def run_set_active(args: argparse.Namespace) -> int:

    with _database().transaction() as session:
        user = _get(session, args.username)
        if not args.active and user.role == "admin" and accounts.count_admins(session) <= 1:
            raise ValueError(f"{user.username!r} is the last active admin; create another first")
        accounts.set_active(session, user, args.active)
        print(f"{user.username!r} {'enabled' if args.active else 'disabled'}")
    return 0
