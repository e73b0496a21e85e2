"""`aogplan seed-demo`: load the household domain and the benchmark splits (images included).

Builds the benchmark first (seed 0, into <data_dir>/benchmark) when it is not there; safe to
run again (what is loaded already is skipped). `make run` does it on first start.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from app.config import get_settings
from app.seed import SPLIT_FILES, seed_demo


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "seed-demo", help="load the demo domain and benchmark data", description=__doc__
    )
    parser.add_argument(
        "--benchmark-dir",
        type=Path,
        help="an existing `aogplan data build` folder to load (default <data_dir>/benchmark)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    folder = args.benchmark_dir
    if folder is not None and not any((folder / f"{s}.jsonl").is_file() for s in SPLIT_FILES):
        names = ", ".join(f"{s}.jsonl" for s in SPLIT_FILES)
        raise FileNotFoundError(f"--benchmark-dir {folder}: none of {names} there")
    settings = get_settings()
    seed_demo(settings, benchmark_dir=args.benchmark_dir)
    print(f"demo data ready in {settings.data_dir}")
    return 0
