"""The garbage collector's settings for a process that serves plans (the service, its planner
processes): `tune_gc()` once it has started."""

from __future__ import annotations

import gc

_tuned = False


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
