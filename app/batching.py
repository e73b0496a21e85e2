"""Adaptive micro-batching for POST /plan.

Concurrent requests are gathered into one forward pass, as BentoML's adaptive batching or Ray
Serve's `@serve.batch` do. A batch is flushed when it holds `max_batch_size` items, or
`max_wait_ms` after it started collecting, or when it is as large as the concurrency the last
few passes saw (their requests plus those that queued while they ran: a lone client's request
goes at once instead of waiting for company that never comes; a crowd waits for itself).
While one batch runs (in a worker thread, so the event loop keeps accepting requests) the next
one fills up, so under load batches grow by themselves and a lone request waits at most
`max_wait_ms`, usually not at all.

A request that finds nothing to share a pass with (no other request pending, the forward
thread idle, the last few passes alone too) plans on the event loop itself (`inline_lone`):
handing one plan to the thread and back costs about a tenth of an "aog" plan's CPU, and the
loop would only wait for it (a request that arrives meanwhile is read when the plan is done:
it would have waited for that pass in the forward thread too). Requests that arrive together
still batch: a request yields to
the loop once before it decides, so that the others read in the same poll reach `submit()`
too, and after a crowd the next few lone requests go through the queue, whose passes
measure the concurrency again.

`enabled=False` is the naive mode (one forward pass per request, still off the event loop),
kept selectable so that the serving benchmark can compare the two (docs/benchmarks.md).

The batcher knows nothing about models: it calls `run_batch(key, payloads)`, where `key`
groups payloads that may share one call (for /plan: the decoder) and the call returns one
result per payload, in order.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import deque
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)

RECENT_BATCHES = 8

RunBatch = Callable[[Hashable, list[Any]], Sequence[Any]]


@dataclass
class BatchStats:
    """Counters a test or the benchmark reads to see that batching happens."""

    calls: int = 0  # run_batch calls (forward passes)
    items: int = 0  # payloads served
    largest: int = 0  # biggest batch so far
    sizes: list[int] = field(default_factory=list)  # the last 1,000 batch sizes

    def record(self, size: int) -> None:
        self.calls += 1
        self.items += size
        self.largest = max(self.largest, size)
        self.sizes.append(size)
        del self.sizes[:-1000]


@dataclass
class _Pending:
    key: Hashable
    payload: Any
    future: asyncio.Future
    enqueued: float


class MicroBatcher:
    """Gathers `submit()` calls into `run_batch` calls; see the module docstring."""

    def __init__(
        self,
        run_batch: RunBatch,
        *,
        max_batch_size: int = 64,
        max_wait_ms: float = 5.0,
        enabled: bool = True,
        bulk_batch_size: int | None = None,
        inline_lone: bool = True,
    ) -> None:
        if max_batch_size < 1:
            raise ValueError(f"max_batch_size must be >= 1, got {max_batch_size}")
        if max_wait_ms < 0:
            raise ValueError(f"max_wait_ms must be >= 0, got {max_wait_ms}")
        self.run_batch = run_batch
        self.max_batch_size = max_batch_size
        # submit_many's batches: a caller's own list waits for nobody, so its batch size can be
        # the one that is cheapest per item rather than the one that bounds a wait.
        self.bulk_batch_size = bulk_batch_size or max_batch_size
        if self.bulk_batch_size < 1:
            raise ValueError(f"bulk_batch_size must be >= 1, got {bulk_batch_size}")
        self.max_wait = max_wait_ms / 1000.0
        self.enabled = enabled
        self.inline_lone = inline_lone
        self.stats = BatchStats()
        self._submitting = 0  # submit() calls not yet answered
        self._running = 0  # passes handed to the forward thread and not yet done
        # One thread: torch already spreads one forward pass over the cores, and two passes at
        # once would only fight for them.
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="plan-forward")
        self._queue: asyncio.Queue[_Pending] | None = None
        self._collector: asyncio.Task | None = None
        self._inflight: list[_Pending] = []
        # The concurrency of the last few passes: the next batch flushes once it is as large as
        # the largest (see the module docstring); a few, so that one pass that happened to see
        # fewer does not halve the next ones. Empty: a first lone request never waits.
        self._recent: deque[int] = deque(maxlen=RECENT_BATCHES)

    async def start(self) -> None:
        if self._collector is None and self.enabled:
            self._queue = asyncio.Queue()
            self._collector = asyncio.create_task(self._collect(), name="plan-micro-batcher")

    async def stop(self) -> None:
        if self._collector is not None:
            self._collector.cancel()
            try:
                await self._collector
            except asyncio.CancelledError:
                pass
            self._collector = None
        waiting = list(self._inflight)
        if self._queue is not None:
            while not self._queue.empty():
                waiting.append(self._queue.get_nowait())
            self._queue = None
        for pending in waiting:
            if not pending.future.done():
                pending.future.set_exception(RuntimeError("the planner is shutting down"))
        self._inflight = []
        self._executor.shutdown(wait=True)

    async def submit(self, key: Hashable, payload: Any) -> Any:
        """One payload's result, computed together with whatever else is pending."""
        loop = asyncio.get_running_loop()
        if not self.enabled:
            result = await loop.run_in_executor(self._executor, self._run, key, [payload])
            return result[0]
        if self._queue is None:
            raise RuntimeError("MicroBatcher.start() was not called")
        self._submitting += 1
        try:
            # Checked before yielding too: inside a crowd the queue's path stays exactly as it
            # is (a yield there alone shrank 8 clients' batches from 7 to 6, measured).
            if self.inline_lone and self._lone():
                await asyncio.sleep(0)  # the requests read in the same poll get here first
                if self._lone() and self._queue.empty():
                    return self._run_inline(key, payload)
            future = loop.create_future()
            await self._queue.put(_Pending(key, payload, future, time.perf_counter()))
            return await future
        finally:
            self._submitting -= 1

    def _lone(self) -> bool:
        """Whether this request has nobody to share a pass with: no other request pending, the
        forward thread idle, and the last few passes alone too (inside a crowd one request
        may find the others still on their way; it waits for them in the queue instead)."""
        return self._submitting == 1 and self._running == 0 and max(self._recent, default=1) <= 1

    def _run_inline(self, key: Hashable, payload: Any) -> Any:
        # Requests that arrive while the loop plans are read after it; this pass saw one.
        self._recent.append(1)
        try:
            return self._run(key, [payload])[0]
        except Exception:
            log.exception("plan batch of 1 failed")
            raise

    async def _in_thread(self, key: Hashable, payloads: list[Any]) -> list[Any]:
        loop = asyncio.get_running_loop()
        self._running += 1
        try:
            return await loop.run_in_executor(self._executor, self._run, key, payloads)
        finally:
            self._running -= 1

    async def submit_many(self, key: Hashable, payloads: Sequence[Any]) -> list[Any]:
        """Results for a list the caller already holds (POST /plan/batch): batches of
        `bulk_batch_size` at once.

        They bypass the queue (no wait is needed to fill them) but share the forward thread.
        """
        results: list[Any] = []
        for start in range(0, len(payloads), self.bulk_batch_size):
            chunk = list(payloads[start : start + self.bulk_batch_size])
            results.extend(await self._in_thread(key, chunk))
        return results

    def _run(self, key: Hashable, payloads: list[Any]) -> list[Any]:
        results = list(self.run_batch(key, payloads))
        if len(results) != len(payloads):
            raise RuntimeError(f"run_batch returned {len(results)} results for {len(payloads)}")
        self.stats.record(len(payloads))
        return results

    async def _collect(self) -> None:
        assert self._queue is not None
        queue = self._queue
        while True:
            first = await queue.get()
            batch = [first]
            # The wait counts from when this batch starts collecting, not from when its oldest
            # item arrived: in a closed loop the clients the previous batch answered come back a
            # few ms later, and a deadline already past (the queued items waited through the
            # previous pass) split a crowd into two groups that never merged again, each paying
            # a forward pass (8 clients: batches of 3 and 5, or 7 and 1). Only a batch smaller
            # than the recent ones waits at all, so a lone request still goes at once.
            deadline = time.perf_counter() + self.max_wait
            while len(batch) < self.max_batch_size:
                try:
                    batch.append(queue.get_nowait())
                    continue
                except asyncio.QueueEmpty:
                    pass
                if len(batch) >= max(self._recent, default=1):
                    break
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    break
                try:
                    batch.append(await asyncio.wait_for(queue.get(), remaining))
                except TimeoutError:
                    break
            live = [p for p in batch if not p.future.cancelled()]
            self._inflight = live
            groups: dict[Hashable, list[_Pending]] = {}
            for pending in live:
                groups.setdefault(pending.key, []).append(pending)
            for key, group in groups.items():
                try:
                    results = await self._in_thread(key, [p.payload for p in group])
                except Exception as exc:  # noqa: BLE001 - handed to every waiting request
                    log.exception("plan batch of %d failed", len(group))
                    for pending in group:
                        if not pending.future.done():
                            pending.future.set_exception(exc)
                    continue
                for pending, result in zip(group, results, strict=True):
                    if not pending.future.done():
                        pending.future.set_result(result)
            # The concurrency this pass saw: its own requests and those that queued while it
            # ran. Counting only the batch would let two groups that take turns (4 and 4 of 8
            # clients) each look like the whole crowd and never wait for the other.
            self._recent.append(len(batch) + queue.qsize())
            self._inflight = []
