"""The `aogplan` command line. Each area registers its subcommands from its own module.

Run `aogplan --help` for the list; `aogplan COMMAND --help` for one command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from app.storage.errors import NotFound

# One module per area; each defines register(subparsers) and sets `func` on its parsers.
COMMAND_MODULES = [
    "app.cli.data",
    "app.cli.serve",
    "app.cli.domain",
    "app.cli.db",
    "app.cli.jobs",
    "app.cli.models",
    "app.cli.worker",
    "app.cli.seed",
    "app.cli.transfer",
    "app.cli.users",
    "app.cli.keys",
    "app.cli.backup",
    "app.cli.bench",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="aogplan", description="Neural task planning with and-or graphs."
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2

    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError, PermissionError, NotFound) as exc:
        # Errors a user can cause (bad files, bad values) end as one readable line.
        print(f"aogplan {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
