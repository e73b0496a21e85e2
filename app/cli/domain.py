"""`aogplan domain validate DIR | install DIR | export DIR | show`: bring your own domain.

A domain folder is `vocabulary.json` plus one or more `*.aog` files (docs/domains.md).
- `validate DIR` lists every problem with its file, line and column and what is allowed;
  exit status 1 when there is any.
- `install DIR` stores it in the configured database (AOGPLAN_DATABASE_URL). Idempotent: a
  changed AOG becomes a new task version, a new task is added; a task the database holds but
  DIR lacks, or a domain of another name, is refused (nothing is stored then).
- `export DIR` writes the stored domain as a folder that installs back unchanged.
- `show` prints the stored domain: its vocabulary and tasks.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from sqlalchemy import func, select

from app.cli.jobs import service_context
from app.models import Annotation
from app.storage.domain import current_domain, domain_row, list_tasks
from app.storage.domain_changes import export_files, install_checked
from app.storage.errors import NotFound
from ml.domain.folder import check_domain_folder


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "domain",
        help="validate, install, export or show a domain (vocabulary + AOG files)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    commands = parser.add_subparsers(dest="domain_command", metavar="SUBCOMMAND", required=True)
    validate = commands.add_parser("validate", help="list every problem of a domain folder")
    validate.add_argument("folder", type=Path, metavar="DIR")
    validate.set_defaults(func=validate_folder)
    install = commands.add_parser("install", help="install a domain folder into the database")
    install.add_argument("folder", type=Path, metavar="DIR")
    install.set_defaults(func=install_folder)
    export = commands.add_parser("export", help="write the stored domain as a folder")
    export.add_argument("folder", type=Path, metavar="DIR")
    export.set_defaults(func=export_folder)
    show = commands.add_parser("show", help="the stored domain: vocabulary and tasks")
    show.set_defaults(func=show_domain)


def _checked(folder: Path) -> Any:

    result = check_domain_folder(folder)
    if result.problems:
        for problem in result.problems:
            print(problem, file=sys.stderr)
        print(f"{len(result.problems)} problems in {folder}", file=sys.stderr)
    return result


def validate_folder(args: argparse.Namespace) -> int:
    result = _checked(args.folder)
    if result.problems:
        return 1
    domain = result.domain
    seen = sum(t.seen for t in domain.tasks.values())
    print(
        f"{args.folder}: domain {domain.name!r} is valid: {len(domain.vocabulary.actions)} "
        f"actions, {len(domain.vocabulary.objects)} objects, "
        f"{len(domain.vocabulary.classes)} scene classes, {len(domain.tasks)} tasks "
        f"({seen} seen, {len(domain.tasks) - seen} unseen)"
    )
    return 0


def install_into(database: Any, folder: Path) -> Any:
    """Validate and install `folder` in one transaction; the report, or None on problems."""

    result = _checked(folder)
    if result.problems:
        return None
    with database.transaction() as session:
        return install_checked(session, result.domain, result.sources)


def install_folder(args: argparse.Namespace) -> int:
    _, database = service_context()
    report = install_into(database, args.folder)
    if report is None:
        return 1
    print(report.summary())
    return 0


def export_folder(args: argparse.Namespace) -> int:

    _, database = service_context()
    with database.transaction(readonly=True) as session:
        files = export_files(session)
    folder: Path = args.folder
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"{folder} is a file, not a folder")
    stale = (
        sorted(p.name for p in folder.glob("*.aog") if p.name not in files)
        if folder.exists()
        else []
    )
    if stale:
        raise ValueError(
            f"{folder} has other .aog files ({', '.join(stale)}) that would be installed too; "
            "export into an empty folder"
        )
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    print(f"wrote {', '.join(files)} to {folder}")
    return 0


def show_domain(args: argparse.Namespace) -> int:

    _, database = service_context()
    with database.transaction(readonly=True) as session:
        try:
            row = domain_row(session)
        except NotFound:
            raise ValueError("no domain installed yet: run `aogplan domain install DIR`") from None
        domain = current_domain(session)
        rows = session.execute(
            select(Annotation.task_id, func.count()).group_by(Annotation.task_id)
        )
        counts = {task_id: n for task_id, n in rows}
        tasks = list_tasks(session)
        vocabulary = domain.vocabulary
        print(f"domain {row.name!r} (hash {row.domain_hash[:12]})")
        print(f"actions: {', '.join(vocabulary.actions)}")
        print(f"objects: {', '.join(vocabulary.objects)}")
        print("scene classes:")
        for cls, attrs in vocabulary.classes:
            shown = "; ".join(f"{a.name}: {', '.join(a.values)}" for a in attrs) or "-"
            print(f"  {cls}: {shown}")
        print("tasks:")
        for task in tasks:
            aog = domain.task(task.name).aog
            print(
                f"  {task.index:>3} {task.name} v{task.current_version} "
                f"{'seen' if task.seen else 'unseen'}: {len(aog.parses())} parses, "
                f"{len(aog.or_node_indices)} or-nodes, {counts.get(task.id, 0)} annotations"
                f" - {task.title}"
            )
    return 0
