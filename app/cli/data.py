"""`aogplan data build --seed S --out DIR [--no-images]`: write the household benchmark.

Writes DIR/{train,val,pool,test,test_unseen}.jsonl, DIR/images/*.png and DIR/stats.json
(spec §6), the same bytes for the same seed, and prints the statistics: samples and
infeasible share per task and split, and each or-node's branch frequencies.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from ml.household.dataset import build_benchmark
from ml.household.stats import format_stats


def register(subparsers: Any) -> None:
    data = subparsers.add_parser(
        "data", help="build the household benchmark", description="The benchmark data."
    )
    commands = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    data.set_defaults(func=lambda args: _help(data))
    build = commands.add_parser(
        "build",
        help="write the benchmark splits (JSONL + PNG) and print their statistics",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    build.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="the seed, an integer >= 0 (default 0: the recorded benchmark)",
    )
    build.add_argument("--out", required=True, help="output folder (created if missing)")
    build.add_argument(
        "--no-images", action="store_true", help="skip the PNGs (rows get image: null)"
    )
    build.add_argument(
        "--train-per-task",
        type=_positive,
        default=None,
        help="training samples per task instead of the paper's 215 in all",
    )
    build.set_defaults(func=run_build)


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def run_build(args: argparse.Namespace) -> int:

    start = time.perf_counter()
    stats = build_benchmark(
        args.seed, args.out, train_per_task=args.train_per_task, images=not args.no_images
    )
    print(format_stats(stats))
    print(f"\nwrote {args.out} in {time.perf_counter() - start:.1f} s")
    return 0
