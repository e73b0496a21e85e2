"""`aogplan bench [--quick | --paper-schedule] [--only paper|ours] [--seed S] [--out DIR]
[--data DIR]`: the paper's experiments.

Builds the benchmark splits for the seed (or reads them from --data, as `aogplan data build`
wrote them), trains the AOG-LSTM, generates the pool's samples, trains the Action-LSTM with
the curriculum, every ablation and baseline, in the paper's configuration and in ours, and a
learning curve; prints the report and writes DIR/bench.json, DIR/report.md and the figures.
The full run takes about 20 minutes on 2 cores (docs/benchmark.md is one); --quick runs the
same code on a small schedule in about two minutes (a smoke test: indicative numbers);
--paper-schedule trains the paper's configuration on the paper's own epoch counts (300 epochs,
tau += 0.2 every K = 100; no learning curve): about 2 hours on 2 cores.

`aogplan bench loop [--quick] [--seeds 0,1] [--k 50,100] [--rankings random,priority]`: the
teaching loop instead (ml/household/benchmark/loop.py): rankings of the review queue, a
simulated oracle reviewer, retraining, accuracy on test, test_unseen and a shifted test set,
recall of wrong labels, calibration; writes DIR/loop.json and DIR/loop.md (after each seed).
About 4 minutes per pipeline (one before, one per ranking and k) per seed on 2 cores.

`aogplan bench distill [--quick] [--seeds 0,1] [--weights 0,0.5] [--reviews 100]`: the
Action-LSTM against its teacher (ml/household/benchmark/distill.py): one student per
distillation weight, before and after a round of reviews, on test, test_unseen and the
shifted test set; writes DIR/distill.json and DIR/distill.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"the seed is an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"the seed is an integer >= 0, got {value}")
    return value


def register(subparsers: Any) -> None:
    bench = subparsers.add_parser(
        "bench",
        help="train every model and print the paper's tables with our numbers",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    bench.add_argument(
        "what",
        nargs="?",
        choices=["paper", "loop", "distill"],
        default="paper",
        help="paper: the paper's tables (default); loop: the teaching loop; distill: the "
        "Action-LSTM against its teacher",
    )
    schedule = bench.add_mutually_exclusive_group()
    schedule.add_argument("--quick", action="store_true", help="a small schedule (minutes)")
    schedule.add_argument(
        "--paper-schedule",
        action="store_true",
        help="paper: the paper's epoch counts and K = 100 for its configuration (hours)",
    )
    bench.add_argument(
        "--only",
        choices=["paper", "ours"],
        default=None,
        help="paper: one configuration's pipeline and learning curve (default: both)",
    )
    bench.add_argument(
        "--seeds", type=_seeds, default=None, help="loop: comma-separated seeds (default: --seed)"
    )
    bench.add_argument(
        "--k", type=_ks, default=(50, 100), help="loop: reviews per run, comma-separated (50,100)"
    )
    bench.add_argument(
        "--rankings",
        type=_rankings,
        default=None,
        help="loop: rankings reviewed and retrained on, comma-separated (default "
        "random,uncertainty,priority; every ranking's recall is reported)",
    )
    bench.add_argument(
        "--weights",
        type=_weights,
        default=(0.0, 0.5),
        help="distill: distillation weights in [0, 1], comma-separated (0,0.5)",
    )
    bench.add_argument(
        "--reviews", type=int, default=100, help="distill: reviews in the round (100)"
    )
    bench.add_argument("--seed", type=_seed, default=0, help="the seed (default 0)")
    bench.add_argument("--out", default="bench-out", help="output folder (default bench-out)")
    bench.add_argument(
        "--data", default=None, help="read the splits from this folder instead of building them"
    )
    bench.set_defaults(func=_run)


def _seeds(text: str) -> tuple[int, ...]:
    return tuple(_seed(part) for part in text.split(","))


def _ks(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"k: comma-separated integers, got {text!r}") from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"every k must be >= 1, got {text!r}")
    return values


def _rankings(text: str) -> tuple[str, ...]:
    # Deferred: the ranking names live with the benchmark's report, imported only when asked.
    from ml.household.benchmark.loop_report import RANKINGS

    values = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [v for v in values if v not in RANKINGS]
    if not values or unknown:
        raise argparse.ArgumentTypeError(
            f"rankings: comma-separated, each one of {', '.join(RANKINGS)}; got {text!r}"
        )
    return values


def _weights(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"weights: comma-separated numbers, got {text!r}"
        ) from None
    if not all(0 <= v <= 1 for v in values):
        raise argparse.ArgumentTypeError(f"every weight must be in [0, 1], got {text!r}")
    return values


def _run(args: argparse.Namespace) -> int:
    if args.what == "loop":
        return _run_loop(args)
    if args.what == "distill":
        return _run_distill(args)
    # Deferred: torch loads only when the benchmark runs, not for `aogplan --help`.
    from ml.household.benchmark.charts import charts_available
    from ml.household.benchmark.run import run_bench

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    results = run_bench(
        seed=args.seed,
        quick=args.quick,
        out=args.out,
        data_dir=args.data,
        log=log,
        paper_schedule=args.paper_schedule,
        only=args.only,
    )
    print((Path(args.out) / "report.md").read_text(encoding="utf-8"))
    charts = (
        ", training_curves.png, aog_training.png, learning_curve.png" if charts_available() else ""
    )
    log(f"wrote {args.out}/bench.json, report.md{charts} ({results['wall_seconds'] / 60:.1f} min)")
    return 0


def _run_loop(args: argparse.Namespace) -> int:
    # Deferred: torch loads only when the benchmark runs, not for `aogplan --help`.
    from ml.household.benchmark.loop import run_loop_bench

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    seeds = args.seeds or (args.seed,)
    kwargs = {"rankings": args.rankings} if args.rankings else {}
    results = run_loop_bench(seeds, args.k, quick=args.quick, out=args.out, log=log, **kwargs)
    print((Path(args.out) / "loop.md").read_text(encoding="utf-8"))
    log(f"wrote {args.out}/loop.json, loop.md ({results['wall_seconds'] / 60:.1f} min)")
    return 0


def _run_distill(args: argparse.Namespace) -> int:
    # Deferred: torch loads only when the benchmark runs, not for `aogplan --help`.
    from ml.household.benchmark.distill import run_distill_bench

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    seeds = args.seeds or (args.seed,)
    results = run_distill_bench(
        seeds, args.weights, reviews=args.reviews, quick=args.quick, out=args.out, log=log
    )
    print((Path(args.out) / "distill.md").read_text(encoding="utf-8"))
    log(f"wrote {args.out}/distill.json, distill.md ({results['wall_seconds'] / 60:.1f} min)")
    return 0
