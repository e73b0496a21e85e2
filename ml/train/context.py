"""The conditions a block of torch work runs in: its thread count and eval mode.

    with torch_threads(1), eval_mode(model):
        ...

Why one intra-op thread by default, in training, generation and planning alike: their steps
are many small tensor operations (a batch is ~40 plans of ~10 steps; matrix products of a
few MFLOP), too small for intra-op parallelism to pay for its synchronisation, and the work
shares the machine with the web service and other jobs. Measured on our shared 2-core box
(docs/benchmarks.md): two OpenMP threads made planning 1,000 scenes 10-100x slower,
generation 6x slower, and a training step 1.3-9x slower than one thread. Pass more threads
on a big idle machine. The count is per calling thread (OpenMP), so setting it here never
changes what another thread of the process runs with.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from typing import Any

import torch

DEFAULT_THREADS = 1


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[int]:
    """Run the block with `n` intra-op threads in this thread, then restore the count."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"threads={n!r}; must be an integer >= 1")
    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield n
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@contextlib.contextmanager
def eval_mode(model: Any) -> Iterator[Any]:
    """Run the block with `model` in eval mode, then put back the mode it had.

    eval() and train() walk every submodule (~1 ms a batch for ours): a served model is in
    eval mode already, so only a model in training mode is switched and put back.
    """
    was_training = model.training
    if was_training:
        model.eval()
    try:
        yield model
    finally:
        if was_training:
            model.train()
