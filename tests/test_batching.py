"""The /plan micro-batcher: concurrent requests share forward passes; a lone one barely waits."""

from __future__ import annotations

import asyncio
import threading
import time

import pytest

from app.batching import MicroBatcher


class Recorder:
    """A run_batch that records each call's size and takes `cost` seconds, like a forward pass."""

    def __init__(self, cost: float = 0.0) -> None:
        self.cost = cost
        self.calls: list[tuple[str, list[int]]] = []
        self.threads: set[str] = set()

    def __call__(self, key: str, payloads: list[int]) -> list[int]:
        self.calls.append((key, list(payloads)))
        self.threads.add(threading.current_thread().name)
        time.sleep(self.cost)
        return [p * 10 for p in payloads]


def run(coro):
    return asyncio.run(coro)


def test_concurrent_requests_share_forward_passes() -> None:
    recorder = Recorder(cost=0.005)

    async def main() -> list[int]:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=5)
        await batcher.start()
        try:
            return await asyncio.gather(*(batcher.submit("constrained", i) for i in range(32)))
        finally:
            await batcher.stop()

    results = run(main())
    assert results == [i * 10 for i in range(32)]  # each caller gets its own answer, in order
    assert len(recorder.calls) <= 4, [len(p) for _, p in recorder.calls]
    assert sum(len(p) for _, p in recorder.calls) == 32
    # The forward pass runs off the event loop.
    assert recorder.threads and all(t.startswith("plan-forward") for t in recorder.threads)


def test_batches_never_exceed_the_max_size() -> None:
    recorder = Recorder(cost=0.002)

    async def main() -> None:
        batcher = MicroBatcher(recorder, max_batch_size=8, max_wait_ms=5)
        await batcher.start()
        try:
            await asyncio.gather(*(batcher.submit("k", i) for i in range(50)))
        finally:
            await batcher.stop()

    run(main())
    sizes = [len(p) for _, p in recorder.calls]
    assert max(sizes) == 8 and sum(sizes) == 50
    assert len(sizes) <= 8  # ceil(50 / 8) = 7, plus at most one partial flush


def test_a_lone_request_goes_at_once_instead_of_waiting_the_max_wait() -> None:
    recorder = Recorder(cost=0.0)
    # So long that waiting it even once would show whatever the machine's load.
    max_wait_ms = 20_000.0

    async def main() -> float:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=max_wait_ms)
        await batcher.start()
        start = time.perf_counter()
        try:
            for i in range(20):
                assert await batcher.submit("k", i) == i * 10
        finally:
            await batcher.stop()
        return time.perf_counter() - start

    # Twenty requests one after the other take less than one max wait in all.
    assert run(main()) < max_wait_ms / 1000
    assert len(recorder.calls) == 20  # alone, each request is its own batch


def test_a_lone_request_plans_on_the_event_loop_and_a_crowd_in_the_forward_thread() -> None:
    recorder = Recorder()

    async def main() -> None:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=5)
        await batcher.start()
        try:
            assert await batcher.submit("k", 1) == 10
            assert recorder.threads == {threading.current_thread().name}
            recorder.threads.clear()
            # Eight at once: shared passes, off the loop.
            assert await asyncio.gather(*(batcher.submit("k", i) for i in range(8))) == [
                i * 10 for i in range(8)
            ]
            assert recorder.threads and all(t.startswith("plan-forward") for t in recorder.threads)
            assert sum(len(p) for _, p in recorder.calls[1:]) == 8 and len(recorder.calls) <= 3
        finally:
            await batcher.stop()

    run(main())


def test_after_a_crowd_lone_requests_go_through_the_queue_until_the_crowd_is_gone() -> None:
    # Inside a crowd one request may find the others still on their way: it must not plan
    # alone on the loop. Once the last few passes were alone, lone requests plan inline again.
    from app.batching import RECENT_BATCHES

    recorder = Recorder()
    loop_thread = threading.current_thread().name

    async def main() -> list[str]:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=5)
        await batcher.start()
        where = []
        try:
            await asyncio.gather(*(batcher.submit("k", i) for i in range(8)))
            for i in range(RECENT_BATCHES + 2):
                recorder.threads.clear()
                assert await batcher.submit("k", i) == i * 10
                (thread,) = recorder.threads
                where.append("loop" if thread == loop_thread else "forward")
        finally:
            await batcher.stop()
        return where

    where = run(main())
    assert where[0] == "forward" and where[-1] == "loop", where


def test_a_lone_request_waits_for_a_forward_pass_already_running() -> None:
    # While the forward thread plans a bulk list, a lone request joins the thread's line
    # instead of planning beside it on the loop.
    recorder = Recorder(cost=0.05)

    async def main() -> None:
        batcher = MicroBatcher(recorder, max_batch_size=4, max_wait_ms=5)
        await batcher.start()
        try:
            bulk = asyncio.ensure_future(batcher.submit_many("k", list(range(8))))
            await asyncio.sleep(0.01)  # the first chunk is running
            assert await batcher.submit("k", 100) == 1000
            await bulk
        finally:
            await batcher.stop()

    run(main())
    assert all(t.startswith("plan-forward") for t in recorder.threads), recorder.threads


def test_different_keys_go_to_separate_calls() -> None:
    recorder = Recorder()

    async def main() -> list[int]:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=5)
        await batcher.start()
        try:
            jobs = [batcher.submit("greedy" if i % 2 else "constrained", i) for i in range(10)]
            return await asyncio.gather(*jobs)
        finally:
            await batcher.stop()

    assert run(main()) == [i * 10 for i in range(10)]
    for key, payloads in recorder.calls:
        assert all((p % 2 == 1) == (key == "greedy") for p in payloads)


def test_naive_mode_runs_one_forward_pass_per_request() -> None:
    recorder = Recorder(cost=0.001)

    async def main() -> list[int]:
        batcher = MicroBatcher(recorder, max_batch_size=64, max_wait_ms=5, enabled=False)
        await batcher.start()
        try:
            return await asyncio.gather(*(batcher.submit("k", i) for i in range(16)))
        finally:
            await batcher.stop()

    assert run(main()) == [i * 10 for i in range(16)]
    assert [len(p) for _, p in recorder.calls] == [1] * 16


def test_submit_many_runs_full_batches() -> None:
    recorder = Recorder()

    async def main() -> list[int]:
        batcher = MicroBatcher(recorder, max_batch_size=10, max_wait_ms=5)
        await batcher.start()
        try:
            return await batcher.submit_many("k", list(range(25)))
        finally:
            await batcher.stop()

    assert run(main()) == [i * 10 for i in range(25)]
    assert [len(p) for _, p in recorder.calls] == [10, 10, 5]


def test_a_failing_batch_fails_its_requests_and_the_batcher_keeps_serving() -> None:
    def flaky(key: str, payloads: list[int]) -> list[int]:
        if -1 in payloads:
            raise RuntimeError("boom")
        return payloads

    async def main() -> None:
        batcher = MicroBatcher(flaky, max_batch_size=64, max_wait_ms=1)
        await batcher.start()
        try:
            with pytest.raises(RuntimeError, match="boom"):
                await batcher.submit("k", -1)
            assert await batcher.submit("k", 3) == 3
        finally:
            await batcher.stop()

    run(main())


def test_bad_settings_are_refused_with_their_name() -> None:
    with pytest.raises(ValueError, match="max_batch_size"):
        MicroBatcher(Recorder(), max_batch_size=0)
    with pytest.raises(ValueError, match="max_wait_ms"):
        MicroBatcher(Recorder(), max_wait_ms=-1)


# --- through the app: POST /plan requests really share forward passes ---------------------------


@pytest.fixture(scope="module")
def served_settings(tmp_path_factory):
    from api_helpers import make_settings, prepare_database, register_model

    settings = make_settings(tmp_path_factory.mktemp("batching"), plan_batch_max_wait_ms=5.0)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    return settings


def _concurrent_plans(settings, n: int):
    from api_helpers import PLAN_BODY, api_key, serving

    from app.main import create_app

    app = create_app(settings)
    headers = api_key(settings, "plan")

    async def main():
        async with serving(app) as client:
            await client.post("/plan", json=PLAN_BODY, headers=headers)  # warm up
            stats = app.state.planner.batcher.stats
            calls_before, items_before = stats.calls, stats.items
            responses = await asyncio.gather(
                *(client.post("/plan", json=PLAN_BODY, headers=headers) for _ in range(n))
            )
            return responses, stats.calls - calls_before, stats.items - items_before

    return run(main())


def test_32_concurrent_plan_requests_share_a_few_forward_passes(served_settings) -> None:
    responses, calls, items = _concurrent_plans(served_settings, 32)
    assert [r.status_code for r in responses] == [200] * 32
    plans = {tuple((s["action"], s["object"]) for s in r.json()["plan"]) for r in responses}
    assert len(plans) == 1  # the same request gets the same plan, batched or not
    assert items == 32
    assert calls <= 8, f"{calls} forward passes for 32 concurrent requests"


def test_a_lone_plan_request_planned_on_the_loop_answers_as_the_forward_thread_does(
    served_settings,
) -> None:
    from api_helpers import PLAN_BODY, api_key, serving

    from app.main import create_app

    app = create_app(served_settings)
    headers = api_key(served_settings, "plan")

    async def main() -> list[bytes]:
        async with serving(app) as client:
            batcher = app.state.planner.batcher
            answers = []
            for inline in (True, False, True):
                batcher.inline_lone = inline
                response = await client.post("/plan", json=PLAN_BODY, headers=headers)
                assert response.status_code == 200, response.text
                answers.append(response.content)
            return answers

    inline, threaded, again = run(main())
    assert inline == threaded == again


def test_naive_mode_runs_one_forward_pass_per_plan_request(served_settings) -> None:
    naive = served_settings.model_copy(update={"plan_batching": False})
    responses, calls, items = _concurrent_plans(naive, 16)
    assert [r.status_code for r in responses] == [200] * 16
    assert (calls, items) == (16, 16)
