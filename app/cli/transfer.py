"""`aogplan import scenes FILE.jsonl`, `aogplan import coco FILE.json`, `aogplan export FILE.jsonl`.

Scenes + annotations travel as JSONL in the format `aogplan data build` writes (see
app/storage/transfer.py); boxes come in from COCO JSON. Imports print what they did and every
rejected row with its line number (or COCO element) and the reason; the exit status is 1 when
any row was rejected, so a script notices.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from app.cli.jobs import service_context
from app.storage.coco import import_coco as run_import
from app.storage.export import export_jsonl
from app.storage.transfer import import_jsonl_file

SPLITS = ("train", "val", "test", "test_unseen", "pool")


def register(subparsers: Any) -> None:
    importing = subparsers.add_parser(
        "import", help="import scenes (JSONL) or boxes (COCO JSON)", description=__doc__
    )
    kinds = importing.add_subparsers(dest="import_kind", metavar="KIND", required=True)
    scenes = kinds.add_parser("scenes", help="scenes + annotations from JSONL")
    scenes.add_argument("file", type=Path)
    scenes.set_defaults(func=import_scenes)
    coco = kinds.add_parser("coco", help="scenes from the boxes of a COCO JSON file")
    coco.add_argument("file", type=Path)
    coco.add_argument("--images", type=Path, help="folder with the images the file names")
    coco.add_argument("--split", default="pool", choices=SPLITS, help="(default pool)")
    coco.set_defaults(func=import_coco)

    export = subparsers.add_parser("export", help="export scenes + annotations as JSONL")
    export.add_argument("file", type=Path, help="where to write (- for stdout)")
    export.add_argument("--split", action="append", choices=SPLITS, help="only these (repeat)")
    export.add_argument(
        "--images", action="store_true", help="copy the images next to FILE (images/...)"
    )
    export.set_defaults(func=export_scenes)


def _report(report: Any) -> int:
    print(report.summary())
    return 1 if report.rejected else 0


def import_scenes(args: argparse.Namespace) -> int:

    settings, database = service_context()
    return _report(import_jsonl_file(database, settings, args.file))


def import_coco(args: argparse.Namespace) -> int:

    if not args.file.is_file():
        raise FileNotFoundError(f"no such file: {args.file}")
    if args.images is not None and not args.images.is_dir():
        raise FileNotFoundError(f"--images {args.images}: not a folder")
    try:
        data = json.loads(args.file.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{args.file}: not a JSON file ({exc})") from None
    settings, database = service_context()
    report = run_import(database, settings, data, split=args.split, images_dir=args.images)
    return _report(report)


def export_scenes(args: argparse.Namespace) -> int:

    settings, database = service_context()
    to_stdout = str(args.file) == "-"
    if args.images and to_stdout:
        raise ValueError("--images needs a FILE to put the images next to, not stdout")
    with database.transaction(readonly=True) as session:
        if to_stdout:
            count = export_jsonl(session, sys.stdout, splits=args.split)
        else:
            args.file.parent.mkdir(parents=True, exist_ok=True)
            with args.file.open("w", encoding="utf-8") as out:
                count = export_jsonl(
                    session,
                    out,
                    splits=args.split,
                    settings=settings,
                    images_to=args.file.parent if args.images else None,
                )
    print(f"exported {count} rows" + ("" if to_stdout else f" to {args.file}"), file=sys.stderr)
    return 0
