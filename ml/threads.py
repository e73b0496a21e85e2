"""The torch intra-op thread count for a block of work: `with torch_threads(1): ...`.

Why one thread by default in generation and planning (issue 7, docs/benchmarks.md): their
steps are many small tensor operations, and on our 2-core machine, shared with the service and
other jobs, two OpenMP threads made planning 1,000 scenes 10-100x slower (each operation waits
for the second core) and generation 6x slower. The count is per calling thread (OpenMP), so
setting it here never changes what another thread of the process runs with.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[int]:
    """Run the block with `n` intra-op threads in this thread, then restore the count."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"threads={n!r}; must be an integer >= 1")
    import torch

    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield n
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
