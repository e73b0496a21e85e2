"""The garbage collector's settings for a process that serves plans (the service, its planner
processes): `tune_gc()` once it has started, `paused()` around a bulk request."""

from __future__ import annotations

import contextlib
import gc
import threading
import time
from collections.abc import Iterator

_tuned = False
_pausing = 0  # blocks inside `paused()` now, in any thread
_enable_after = False  # whether the collector was on when the first of them began
_since = 0.0  # when it last collected or began pausing (time.monotonic())
_lock = threading.Lock()
# Bulk requests that overlap without a gap would keep the collector off for good: the cycles
# the service's other requests leave would pile up. A block that begins when it has been off
# this long collects first (a few ms, at most once a second).
MAX_PAUSE_SECONDS = 1.0


def tune_gc() -> None:
    """Once per process, after the first start: freeze what starting allocated (torch, the
    domain, the models: a quarter of a million objects) out of the collector's reach, and
    collect young objects less often.

    A request allocates thousands of small objects (JSON, validation, the scene); with the
    default thresholds each young collection could escalate into a full pass over everything
    torch left in memory. Measured on the 2-core machine (docs/benchmarks.md): parsing
    and validating a 1,000-scene POST /plan/batch body took 3x less CPU. Objects frozen here are
    still freed by reference counting; only cycles among them would stay.
    """
    global _tuned
    if _tuned:
        return
    _tuned = True
    gc.collect()
    gc.freeze()
    young, middle, old = gc.get_threshold()
    gc.set_threshold(max(young, 20_000), middle, old)


@contextlib.contextmanager
def paused() -> Iterator[None]:
    """No cyclic garbage collection while the block runs (in any thread), as long as any such
    block runs; reference counting still frees everything as ever.

    A 1,000-scene POST /plan/batch allocates some 150,000 containers, the parsed body and the
    answers, all alive until it is answered and none in a cycle: each young collection in
    between walks them for nothing, and one in ten escalates to an older generation (measured
    on the 2-core machine: 3 to 5 collections a batch, 8-25 ms of its ~110). Collection
    resumes when the last block ends, by then over what the request has freed; while blocks
    overlap without a gap, one beginning collects once MAX_PAUSE_SECONDS have passed."""
    global _pausing, _enable_after, _since
    with _lock:
        if _pausing == 0:
            _enable_after = gc.isenabled()
            gc.disable()
            _since = time.monotonic()
        elif time.monotonic() - _since > MAX_PAUSE_SECONDS:
            gc.collect()
            _since = time.monotonic()
        _pausing += 1
    try:
        yield
    finally:
        with _lock:
            _pausing -= 1
            if _pausing == 0 and _enable_after:
                gc.enable()
