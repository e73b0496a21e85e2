"""The cyclic collector paused around bulk requests (app.gc_tuning.paused): off while any block
runs, restored after, and never off for good while blocks overlap."""

from __future__ import annotations

import gc
import time
import weakref

import app.gc_tuning as gc_tuning


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref:
    """A reference cycle that only the collector frees; a weak reference to it."""
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_the_collector_is_off_inside_and_as_it_was_after() -> None:
    assert gc.isenabled()
    with gc_tuning.paused():
        assert not gc.isenabled()
        with gc_tuning.paused():  # nested, or from another thread: still off
            assert not gc.isenabled()
        assert not gc.isenabled()  # the outer block still runs
    assert gc.isenabled()
    gc.disable()  # off already: a block leaves it off
    try:
        with gc_tuning.paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_blocks_that_overlap_without_a_gap_still_collect(monkeypatch) -> None:
    with gc_tuning.paused():
        garbage = _cycle()
        # Off "since" a moment still to come: not yet too long, whatever the machine's pace.
        monkeypatch.setattr(gc_tuning, "_since", time.monotonic() + 3600)
        with gc_tuning.paused():
            assert garbage() is not None  # no collection yet: it has not been off long
        monkeypatch.setattr(gc_tuning, "_since", time.monotonic() - 2 * gc_tuning.MAX_PAUSE_SECONDS)
        with gc_tuning.paused():  # off for too long: this one collects first
            assert garbage() is None
            assert not gc.isenabled()
    assert gc.isenabled()
