"""`aogplan jobs run KIND [--wait] [--param KEY=VALUE ...]`, `jobs list`, `jobs show ID`,
`jobs cancel ID`.

Parameters: `--param seed=1 --param config.epochs=50 --param tasks='["make_tea"]'`; a dotted
key sets a nested field, a value is read as JSON when it parses (numbers, true/false, lists)
and as text otherwise. `--wait` follows the job with a progress bar (epochs, loss, ETA) and
prints what it produced; a worker runs it (`aogplan worker`, or the service's own), or this
process with `--local`.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import threading
import time
from typing import Any

from app.config import get_settings
from app.db import get_database, upgrade
from app.jobs import JOB_KINDS, queue
from app.jobs.worker import Worker
from app.storage.errors import Conflict, NotFound


def register(subparsers: Any) -> None:

    parser = subparsers.add_parser("jobs", help="background jobs: run, list, show, cancel")
    commands = parser.add_subparsers(dest="jobs_command", metavar="SUBCOMMAND", required=True)

    run = commands.add_parser(
        "run",
        help="enqueue a job",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    run.add_argument("kind", choices=list(JOB_KINDS), metavar="KIND", help=", ".join(JOB_KINDS))
    run.add_argument("--param", action="append", default=[], metavar="KEY=VALUE")
    run.add_argument("--wait", action="store_true", help="follow its progress until it ends")
    run.add_argument("--local", action="store_true", help="run it in this process (implies --wait)")
    run.add_argument("--parallel", action="store_true", help="even if one of its kind is active")
    run.add_argument("--priority", type=int, default=0, help="higher runs first (default 0)")
    run.set_defaults(func=run_job)

    listing = commands.add_parser("list", help="recent jobs, newest first")
    listing.add_argument("--state", help="queued, running, succeeded, failed or cancelled")
    listing.add_argument("--kind")
    listing.add_argument("--limit", type=int, default=20)
    listing.set_defaults(func=list_jobs)

    show = commands.add_parser("show", help="a job's state, progress, result and log")
    show.add_argument("job_id", type=int)
    show.set_defaults(func=show_job)

    cancel = commands.add_parser("cancel", help="cancel a queued or running job")
    cancel.add_argument("job_id", type=int)
    cancel.set_defaults(func=cancel_job)


def parse_params(pairs: list[str]) -> dict[str, Any]:
    """["a=1", "config.epochs=5", "name=x"] -> {"a": 1, "config": {"epochs": 5}, "name": "x"}."""
    params: dict[str, Any] = {}
    for pair in pairs:
        key, sep, text = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--param {pair!r}: expected KEY=VALUE")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        target = params
        *parents, leaf = key.split(".")
        for part in parents:
            target = target.setdefault(part, {})
            if not isinstance(target, dict):
                raise ValueError(f"--param {pair!r}: {part!r} is already a value, not an object")
        target[leaf] = value
    return params


def service_context():  # type: ignore[no-untyped-def]
    """The settings and the migrated database every command works on."""

    settings = get_settings()
    database = get_database(settings)
    if settings.migrate_on_start:
        upgrade(database)
    return settings, database


def run_job(args: argparse.Namespace) -> int:

    settings, database = service_context()
    params = parse_params(args.param)
    try:
        with database.transaction() as session:
            job = queue.enqueue(
                session,
                args.kind,
                params,
                max_attempts=settings.job_max_attempts,
                priority=args.priority,
                allow_parallel=args.parallel,
                created_by="cli",
            )
            job_id = job.id
    except Conflict as exc:
        print(f"aogplan jobs run: {exc}", file=sys.stderr)
        return 1
    print(f"job {job_id} ({args.kind}) queued")
    if args.local:
        return _run_here(settings, database, job_id)
    if not args.wait:
        return 0
    return follow(database, job_id)


def _run_here(settings: Any, database: Any, job_id: int) -> int:

    worker = Worker(settings, database=database, worker_id=None)
    thread = threading.Thread(target=worker.run_once, kwargs={"job_id": job_id}, daemon=True)
    thread.start()
    try:
        return follow(database, job_id, worker_hint=False)
    except KeyboardInterrupt:
        worker.stop()  # the job stops at its next epoch and goes back to the queue
        raise
    finally:
        thread.join()


def follow(database: Any, job_id: int, *, worker_hint: bool = True, poll_s: float = 0.5) -> int:
    """Show the job's progress until it ends; print its result; exit status 0 if it succeeded."""

    bar = ProgressBar(sys.stdout)
    waited_queued = time.monotonic()
    hinted = False
    while True:
        with database.transaction(readonly=True) as session:
            job = queue.get_job(session, job_id)
            state, progress, result, error = job.state, dict(job.progress), job.result, job.error
        if (
            state == "queued"
            and worker_hint
            and not hinted
            and time.monotonic() - waited_queued > 5
        ):
            print(
                "still queued: is a worker running? (`aogplan worker`, `aogplan serve`, or rerun "
                "with --local)",
                file=sys.stderr,
            )
            hinted = True
        if state == "running":
            bar.update(progress)
        if state in ("succeeded", "failed", "cancelled"):
            bar.finish(progress if state == "succeeded" else None)
            break
        time.sleep(poll_s)
    print(f"job {job_id}: {state}" + (f": {error}" if error else ""))
    if result:
        print(describe_result(result))
    return 0 if state == "succeeded" else 1


class ProgressBar:
    """One line `[#####-----] 12/50 train_aog_lstm  loss 0.4321  ETA 0:00:12`."""

    WIDTH = 30

    def __init__(self, stream: Any) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.stage: str | None = None
        self.stage_started = time.monotonic()
        self.stage_first_step = 0
        self.last_line = ""
        self.last_key = ""

    def line(self, progress: dict[str, Any]) -> str:
        step, total = int(progress.get("step", 0)), int(progress.get("total", 0) or 0)
        stage = progress.get("stage")
        if stage != self.stage:
            self.stage, self.stage_started, self.stage_first_step = stage, time.monotonic(), step
        filled = int(self.WIDTH * step / total) if total else 0
        parts = [f"[{'#' * filled}{'-' * (self.WIDTH - filled)}] {step}/{total or '?'}"]
        if stage:
            parts.append(str(stage))
        if progress.get("loss") is not None:
            parts.append(f"loss {progress['loss']:.4f}")
        done = step - self.stage_first_step
        if total and 0 < done and step < total:
            rate = (time.monotonic() - self.stage_started) / done
            parts.append(f"ETA {dt.timedelta(seconds=round(rate * (total - step)))}")
        return "  ".join(parts)

    def update(self, progress: dict[str, Any]) -> None:
        text = self.line(progress)
        # A log file gets a line per step, not one per tick of the ETA.
        key = text if self.tty else text.split("  ETA ")[0]
        if key == self.last_key:
            return
        self.last_key, self.last_line = key, text
        if self.tty:
            self.stream.write("\r" + text.ljust(100))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def finish(self, progress: dict[str, Any] | None) -> None:
        if progress:
            self.update(progress)
        if self.tty and self.last_line:
            self.stream.write("\n")
            self.stream.flush()


def describe_result(result: dict[str, Any]) -> str:
    """What a job produced, for a person: models, sample counts, headline metrics."""
    lines = []
    models = result.get("models") or ({"model": result["model"]} if "model" in result else {})
    for model in models.values():
        lines.append(f"  model: {model['kind']} v{model['version']}")
    if "samples" in result and isinstance(result["samples"], int):
        lines.append(f"  samples: {result['samples']}")
    metrics = result.get("metrics") or {}
    for split, values in metrics.items():
        if isinstance(values, dict):
            shown = {k: v for k, v in values.items() if isinstance(v, int | float)}
            text = ", ".join(f"{k} {v:.3f}" for k, v in list(shown.items())[:6])
            lines.append(f"  {split}: {text}")
    if "seconds" in result:
        lines.append(f"  took {result['seconds']:.1f}s")
    return "\n".join(lines) if lines else json.dumps(result, indent=1)[:2000]


def list_jobs(args: argparse.Namespace) -> int:

    _, database = service_context()
    with database.transaction(readonly=True) as session:
        jobs, total = queue.list_jobs(session, state=args.state, kind=args.kind, limit=args.limit)
        rows = [
            (
                str(j.id),
                j.kind,
                j.state,
                _progress_text(j.progress),
                f"{j.attempts}/{j.max_attempts}",
                j.created_at.strftime("%Y-%m-%d %H:%M:%S"),
            )
            for j in jobs
        ]
    print_table(("id", "kind", "state", "progress", "attempts", "created (UTC)"), rows)
    print(f"{len(rows)} of {total} job(s)")
    return 0


def _progress_text(progress: dict[str, Any]) -> str:
    if not progress.get("total"):
        return "-"
    text = f"{progress.get('step', 0)}/{progress['total']}"
    if progress.get("loss") is not None:
        text += f" loss {progress['loss']:.3f}"
    return text


def print_table(header: tuple[str, ...], rows: list[tuple[str, ...]]) -> None:
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(header)
    ]
    for row in (header, *rows):
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())


def show_job(args: argparse.Namespace) -> int:

    _, database = service_context()
    try:
        with database.transaction(readonly=True) as session:
            job = queue.get_job(session, args.job_id)
            logs = queue.job_logs(session, job.id)
            print(
                f"job {job.id}: {job.kind}, {job.state} (attempt {job.attempts}/{job.max_attempts})"
            )
            print(f"  params: {json.dumps(job.params)}")
            print(f"  progress: {_progress_text(job.progress)}")
            if job.error:
                print(f"  error: {job.error}")
            if job.result:
                print(describe_result(job.result))
            for line in logs:
                print(f"  {line.at.strftime('%H:%M:%S')} [{line.level}] {line.message.rstrip()}")
    except NotFound as exc:
        print(f"aogplan jobs show: {exc}", file=sys.stderr)
        return 1
    return 0


def cancel_job(args: argparse.Namespace) -> int:

    _, database = service_context()
    try:
        with database.transaction() as session:
            job = queue.cancel(session, args.job_id)
            state = job.state
    except (NotFound, Conflict) as exc:
        print(f"aogplan jobs cancel: {exc}", file=sys.stderr)
        return 1
    print(f"job {args.job_id}: {'cancelled' if state == 'cancelled' else 'cancel requested'}")
    return 0
