"""Planner processes beside the service's own: a large POST /plan/batch plans its chunks in
them and in the service's forward thread at once.

Most of a forward pass is Python holding the GIL, so one process plans on one core however
many threads it runs (a 1,000-scene batch topped out near 8,000 plans/s on two cores,
docs/benchmarks.md). A worker is a process of its own (`app.planner_process`, as TorchServe
starts its model workers), holding a `Planner` around the same models as the service: the
service sends it each set of models once, as checkpoint bytes, then chunks of scene rows, and
it answers with the dicts the service's own pass gives (`app.plan_answer`), to the bit
(tests/test_plan_workers.py).

- Workers start with the first POST /plan/batch of a chunk's size or more: a service that
  never plans in bulk starts none, and the batch that starts them plans in the service
  meanwhile.
- A chunk goes to an idle worker, else to the service's own forward thread when no other
  chunk holds it and no batch is being read, else it waits for the first of them to be
  free. While the event loop reads a batch the forward thread would take the GIL from it;
  the workers plan without it.
- A worker that dies, hangs (no answer in CHUNK_TIMEOUT) or answers out of turn is stopped
  and its chunk plans in the service: the answer still comes whole, only later. Lost
  workers start again with a later bulk batch, at most once every RESTART_SECONDS. A chunk
  the worker failed (an error it reported) plans in the service too; the worker stays.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import math
import os
import pickle
import socket
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from app.planner_process import HEADER_SIZE, Row, frame, frame_size, read_frame

log = logging.getLogger(__name__)

# A worker imports torch and the planner before it says it is ready: a few seconds, more on a
# loaded machine.
START_TIMEOUT = 120.0
RESTART_SECONDS = 30.0
# A chunk of 256 plans in well under a second; a worker silent this long is taken for hung.
CHUNK_TIMEOUT = 60.0

_model_sets = itertools.count(1)


class WorkerLost(Exception):
    """A worker died, hung or fell out of step: it is stopped, and its chunk plans here."""


class ChunkFailed(Exception):
    """A worker reported an error for a chunk: the chunk plans here, the worker stays."""


@dataclass(frozen=True)
class ModelSet:
    """The models a worker plans with: the service's planner's, as checkpoint bytes."""

    models: tuple[Any, Any]  # (Action-LSTM, AOG-LSTM), either may be None; kept alive here
    blobs: tuple[bytes | None, bytes | None]
    # What a worker remembers of the set it holds (never reused, unlike an object's id).
    serial: int = 0

    @classmethod
    def of(cls, models: tuple[Any, Any], blobs: tuple[bytes | None, bytes | None]) -> ModelSet:
        return cls(models, blobs, next(_model_sets))


class PlanWorker:
    """One planner process, and its socket. The service talks to it on its event loop (one
    call at a time): a thread per worker would wait for the GIL at every send and reply
    while the loop reads requests (measured: a chunk took twice as long that way)."""

    def __init__(self, index: int) -> None:
        self.index = index
        self.process: subprocess.Popen | None = None
        self.busy = False  # a chunk is on its way to it or back
        self.broken = False  # a call was cut short: its reply may still come, so no more calls
        self.chunks = 0  # chunks it planned
        self._socket: socket.socket | None = None
        self._streams: tuple[asyncio.StreamReader, asyncio.StreamWriter] | None = None
        self._serial = 0  # the ModelSet it holds

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None

    def start(self, timeout: float) -> None:
        """Start the process and wait until it is ready (blocking: a background thread)."""
        # A process of its own (`python -m app.planner_process FD`), not multiprocessing's
        # spawn: that imports the parent's main module again, which a script without a
        # `__main__` guard cannot survive.
        ours, theirs = socket.socketpair()
        self._socket = ours
        with theirs:
            self.process = subprocess.Popen(
                [sys.executable, "-m", "app.planner_process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
                stdin=subprocess.DEVNULL,
                env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
                start_new_session=True,  # a ^C in a terminal reaches the service, which stops it
            )
        ours.settimeout(timeout)
        try:
            with ours.makefile("rb") as reader:
                status, value = read_frame(reader)
        except (OSError, EOFError) as exc:
            raise WorkerLost(
                f"not ready in {timeout:.0f} s ({exc or type(exc).__name__})"
            ) from None
        if status != "ok":
            raise WorkerLost(value)
        ours.setblocking(False)

    async def plan(
        self, models: ModelSet, decoder: str, model: dict, rows: list[Row], threads: int
    ) -> list[dict]:
        """The answers to `rows`, planned with `models` (sent first if it lacks them)."""
        if self._serial != models.serial:
            self._serial = 0
            await self._call(("models", models.blobs))
            self._serial = models.serial
        answers = await self._call(("plan", decoder, model, rows, threads))
        self.chunks += 1
        return answers

    async def _call(self, message: tuple) -> Any:
        try:
            status, value = await asyncio.wait_for(self._exchange(message), CHUNK_TIMEOUT)
        except TimeoutError:
            self.broken = True
            raise WorkerLost(
                f"planner process {self.pid} answered nothing in {CHUNK_TIMEOUT:.0f} s"
            ) from None
        except (OSError, EOFError, asyncio.IncompleteReadError):
            self.broken = True
            raise WorkerLost(self._exited()) from None
        except BaseException:  # cancelled mid-call: the reply would answer the next call
            self.broken = True
            raise
        if status != "ok":
            raise ChunkFailed(value)  # the reply was read whole: still in step
        return value

    async def _exchange(self, message: tuple) -> Any:
        if self._streams is None:
            self._streams = await asyncio.open_unix_connection(sock=self._socket)
        reader, writer = self._streams
        writer.write(frame(message))
        await writer.drain()  # waits while the process reads (a hung one never does)
        header = await reader.readexactly(HEADER_SIZE)
        return pickle.loads(await reader.readexactly(frame_size(header)))

    def _exited(self) -> str:
        code = self.process.poll() if self.process is not None else None
        return f"planner process {self.pid} " + (
            "closed its socket" if code is None else f"exited (code {code})"
        )

    async def stop(self) -> None:
        """Close its socket (it exits when it reads the end) and wait for it."""
        if self._streams is not None:
            # Dropping what it has not read (a hung one reads nothing): nothing is owed it.
            self._streams[1].transport.abort()
        await asyncio.to_thread(self.stop_process)

    def stop_process(self) -> None:
        """The blocking part of `stop`: the socket unless the loop owns it, then the process."""
        if self._streams is None and self._socket is not None:
            self._socket.close()
        if self.process is not None:
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)


class PlanWorkers:
    """Up to `count` planner processes, started on demand (see the module docstring)."""

    def __init__(self, count: int) -> None:
        if count < 0:
            raise ValueError(f"count must be >= 0, got {count}")
        self.count = count
        self.workers: list[PlanWorker] = []  # started, and not lost
        self.lost = 0  # workers lost so far
        self._lock = threading.Lock()
        self._starting: threading.Thread | None = None
        self._booting: PlanWorker | None = None  # the one `_starting` waits for
        self._last_start = -math.inf
        self._started = 0
        self._stopped = False
        self._local_busy = False  # the service's own thread holds a chunk
        self._reading = 0  # batches whose items the event loop is reading
        self._freed = asyncio.Condition()
        self._stopping: set[asyncio.Future] = set()  # lost workers being stopped

    def ready(self) -> bool:
        return bool(self.workers)

    def start(self) -> None:
        """Start the missing workers in a background thread, unless they are starting, or
        were started less than RESTART_SECONDS ago."""
        with self._lock:
            missing = self.count - len(self.workers)
            if self._stopped or self._starting is not None or missing <= 0:
                return
            if time.monotonic() - self._last_start < RESTART_SECONDS:
                return
            self._last_start = time.monotonic()
            self._starting = threading.Thread(
                target=self._start, args=(missing,), name="plan-workers-start", daemon=True
            )
            self._starting.start()

    def wait_started(self, timeout: float | None = None) -> bool:
        """Wait for a start in progress; whether any worker is ready."""
        starting = self._starting
        if starting is not None:
            starting.join(timeout)
        return self.ready()

    def _start(self, missing: int) -> None:
        try:
            for _ in range(missing):
                with self._lock:
                    if self._stopped:
                        return
                    self._started += 1
                    worker = self._booting = PlanWorker(self._started)
                try:
                    worker.start(START_TIMEOUT)
                except Exception as exc:  # noqa: BLE001 - the service plans alone meanwhile
                    if not self._stopped:
                        log.warning("a planner process did not start (%s): bulk plans here", exc)
                    worker.stop_process()
                    continue
                with self._lock:
                    if not self._stopped:
                        self.workers.append(worker)
                        log.info("planner process %s ready", worker.pid)
                        continue
                worker.stop_process()
                return
        finally:
            with self._lock:
                self._starting = self._booting = None

    @contextlib.asynccontextmanager
    async def reading(self) -> AsyncIterator[None]:
        """Around reading a batch's items: its chunks wait for a worker meanwhile."""
        self._reading += 1
        try:
            yield
        finally:
            self._reading -= 1
            async with self._freed:
                self._freed.notify_all()

    def _local_free(self) -> bool:
        return not self._local_busy and not self._reading

    async def run(
        self,
        local: Callable[[], Awaitable[list]],
        remote: Callable[[PlanWorker], Awaitable[list]],
    ) -> list:
        """One chunk's answers: `remote(worker)` with an idle worker, or `local()` when the
        service's own thread is free first (or the worker cannot plan it)."""
        async with self._freed:
            await self._freed.wait_for(lambda: self._idle() is not None or self._local_free())
            worker = self._idle()
            if worker is not None:
                worker.busy = True
            else:
                self._local_busy = True
        try:
            if worker is None:
                return await local()
            try:
                return await remote(worker)
            except WorkerLost as exc:
                self._lose(worker, exc)
            except ChunkFailed as exc:
                log.warning(
                    "planner process %s failed a chunk (%s): it plans here", worker.pid, exc
                )
            return await local()
        finally:
            if worker is not None:
                worker.busy = False
                if worker.broken:
                    self._lose(worker, WorkerLost("a call to it was cut short"))
            else:
                self._local_busy = False
            async with self._freed:
                self._freed.notify_all()

    def _idle(self) -> PlanWorker | None:
        return next((w for w in self.workers if not w.busy), None)

    def _lose(self, worker: PlanWorker, why: Exception) -> None:
        with self._lock:
            if worker not in self.workers:
                return
            self.workers.remove(worker)
            self.lost += 1
        log.warning("planner process lost (%s): its chunk plans here", why)
        task = asyncio.ensure_future(worker.stop())
        self._stopping.add(task)
        task.add_done_callback(self._stopping.discard)

    async def stop(self) -> None:
        """Stop every worker, and any start in progress."""
        with self._lock:
            self._stopped = True
            workers, self.workers = self.workers, []
        await asyncio.to_thread(self._stop_starting)
        await asyncio.gather(*(worker.stop() for worker in workers), *self._stopping)

    def _stop_starting(self) -> None:
        """Kill the process a start waits for until the start gives up (it checks
        `_stopped` before each next one)."""
        deadline = time.monotonic() + START_TIMEOUT
        while (starting := self._starting) is not None and time.monotonic() < deadline:
            booting = self._booting
            if booting is not None and booting.process is not None:
                with contextlib.suppress(OSError):
                    booting.process.kill()
            starting.join(0.1)
