"""The micro-batcher adapts its wait to the concurrency it sees: a lone client is not
held back by the max wait, and a crowd whose requests straggle in still shares one pass."""

from __future__ import annotations

import asyncio
import time

from app.batching import MicroBatcher

# Far above any hand-off or scheduling delay of a loaded machine, so that waiting it would show
# and a straggler 50 ms late is never mistaken for one that does not come.
LONG_WAIT_MS = 20_000.0


def _recorder(calls: list[int]):
    def run_batch(key: str, payloads: list[int]) -> list[int]:
        calls.append(len(payloads))
        return [p + 1 for p in payloads]

    return run_batch


def test_a_lone_client_does_not_wait_for_company() -> None:
    calls: list[int] = []

    async def main() -> list[float]:
        batcher = MicroBatcher(_recorder(calls), max_batch_size=64, max_wait_ms=LONG_WAIT_MS)
        await batcher.start()
        latencies = []
        try:
            for i in range(10):
                started = time.perf_counter()
                assert await batcher.submit("k", i) == i + 1
                latencies.append(time.perf_counter() - started)
        finally:
            await batcher.stop()
        return latencies

    latencies = asyncio.run(main())
    assert calls == [1] * 10
    # Waiting the max wait even once would take 20 s.
    assert sum(latencies) < LONG_WAIT_MS / 1000, latencies


def test_a_crowd_waits_for_its_stragglers() -> None:
    calls: list[int] = []

    async def main() -> None:
        batcher = MicroBatcher(_recorder(calls), max_batch_size=64, max_wait_ms=LONG_WAIT_MS)
        await batcher.start()
        try:
            # Eight clients at once: one pass of eight.
            await asyncio.gather(*(batcher.submit("k", i) for i in range(8)))

            async def late(i: int) -> int:
                await asyncio.sleep(0.05)
                return await batcher.submit("k", i)

            # The same eight, half of them 50 ms late: they still share one pass.
            early = [batcher.submit("k", i) for i in range(4)]
            await asyncio.gather(*early, *(late(i) for i in range(4, 8)))
        finally:
            await batcher.stop()

    asyncio.run(main())
    assert calls[-1] == 8, calls
    assert sum(calls) == 16


def test_a_closed_loop_crowd_that_arrived_staggered_merges_into_one_batch() -> None:
    # Eight clients that each send their next request 1 ms after their answer, the first ones
    # arriving while an earlier pass runs: the batches must grow to all eight, not settle into
    # two groups that take turns (each paying a forward pass).
    calls: list[int] = []

    def run_batch(key: str, payloads: list[int]) -> list[int]:
        calls.append(len(payloads))
        time.sleep(0.01)  # a forward pass
        return payloads

    async def main() -> None:
        # A wait far above the clients' 1 ms think time on any machine; the crowd never waits
        # it out (it flushes once all eight are in), only the last passes after clients finish.
        batcher = MicroBatcher(run_batch, max_batch_size=64, max_wait_ms=1000)
        await batcher.start()

        async def client(i: int) -> None:
            await asyncio.sleep(0.002 * i)
            for _ in range(12):
                await batcher.submit("k", i)
                await asyncio.sleep(0.001)

        try:
            await asyncio.gather(*(client(i) for i in range(8)))
        finally:
            await batcher.stop()

    asyncio.run(main())
    assert sum(calls) == 96
    # Past the staggered start, and before the first clients finish their rounds: mostly all
    # eight together (taking turns, they were batches of 4, or 3 and 5, throughout).
    middle = calls[3:-3]
    assert middle.count(8) >= 0.7 * len(middle), calls


def test_a_callers_own_list_runs_in_bulk_batches() -> None:
    calls: list[int] = []

    async def main() -> list[int]:
        batcher = MicroBatcher(
            _recorder(calls), max_batch_size=8, max_wait_ms=5, bulk_batch_size=20
        )
        await batcher.start()
        try:
            return await batcher.submit_many("k", list(range(45)))
        finally:
            await batcher.stop()

    assert asyncio.run(main()) == [i + 1 for i in range(45)]
    assert calls == [20, 20, 5]


def test_plan_batch_forward_passes_hold_256_scenes() -> None:
    from app.planning import BULK_BATCH_SIZE, PlanService

    service = PlanService(domain=None, models=None, max_batch_size=64)
    assert service.batcher.bulk_batch_size == BULK_BATCH_SIZE == 256
    assert PlanService(None, None, max_batch_size=500).batcher.bulk_batch_size == 500
