"""`aogplan worker`: run background jobs from the queue (standalone, any number of them).

Point several workers, on this machine or others, at one PostgreSQL database
(AOGPLAN_DATABASE_URL) and a shared AOGPLAN_DATA_DIR; each claims jobs atomically. Ctrl-C or
SIGTERM stops a worker gracefully: its running job stops at the next epoch and goes back to
the queue for another worker.
"""

from __future__ import annotations

import argparse
import logging
import signal
from typing import Any

from app.config import get_settings
from app.db import get_database, upgrade
from app.jobs import JOB_KINDS, kind_module
from app.jobs.worker import Worker
from app.registry import clean_stray_files


def register(subparsers: Any) -> None:

    parser = subparsers.add_parser("worker", help="run background jobs", description=__doc__)
    parser.add_argument(
        "--kinds",
        type=lambda text: [k for k in text.split(",") if k],
        help=f"only these job kinds, comma-separated ({', '.join(JOB_KINDS)})",
    )
    parser.add_argument("--max-jobs", type=int, help="exit after running this many jobs")
    parser.add_argument(
        "--exit-when-idle", action="store_true", help="exit once the queue is empty"
    )
    parser.add_argument(
        "--id", dest="worker_id", help="worker id in job records (default host:pid)"
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:

    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    for kind in args.kinds or []:
        kind_module(kind)  # an unknown kind is an error now, not a worker that never works
    settings = get_settings()
    database = get_database(settings)
    if settings.migrate_on_start:
        upgrade(database)
    clean_stray_files(database, settings, min_age_s=settings.job_lease_seconds * 2)
    worker = Worker(settings, database=database, worker_id=args.worker_id, kinds=args.kinds)

    def _stop(signum: int, _frame: Any) -> None:
        print(
            f"aogplan worker: {signal.Signals(signum).name}: stopping after the current step",
            flush=True,
        )
        worker.stop()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    print(f"aogplan worker {worker.worker_id}: waiting for jobs", flush=True)
    done = worker.run_forever(max_jobs=args.max_jobs, exit_when_idle=args.exit_when_idle)
    print(f"aogplan worker {worker.worker_id}: ran {done} job(s); exiting", flush=True)
    return 0
