"""Planner processes (app.plan_workers): a large POST /plan/batch plans its chunks in them and
in the service at once, and answers exactly as the service alone does; a lost process costs
no answer; they stop with the service and plan with the model it serves."""

from __future__ import annotations

import asyncio
import copy
import os
import signal

import pytest
from api_helpers import (
    PLAN_BODY,
    api_client,
    make_settings,
    prepare_database,
    register_model,
    run,
)
from test_plan_batch_chunks import bodies

import app.plan_workers as plan_workers
from app.config import Settings
from app.planning import BULK_BATCH_SIZE
from ml.household import load_household

pytestmark = pytest.mark.slow

N = 2 * BULK_BATCH_SIZE + 40  # three chunks


def batch(n: int = N) -> list[dict]:
    """`n` plain bodies over every task and decoder, with bad and odd items among them."""
    requests = bodies(n, seed=3)
    bad = copy.deepcopy(PLAN_BODY)
    bad["scene"]["objects"][0]["class"] = "mug"
    odd = copy.deepcopy(PLAN_BODY)  # valid, but not the plain form: the per-item path
    odd["scene"]["objects"][0]["bbox"][0] = 0  # an int
    for at in (0, 300, n):
        requests.insert(at, bad)
    requests.insert(7, odd)
    return requests


def served(tmp_path, name: str, workers: int):
    settings = make_settings(tmp_path / name, plan_workers=workers, plan_batch_limit=N + 10)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    return settings


def started(client) -> plan_workers.PlanWorkers:
    """The service's planner processes, once the first bulk batch has started them."""
    pool = client.app.state.planner.workers
    assert pool.wait_started(120), "no planner process started"
    return pool


def test_planner_processes_answer_byte_for_byte_as_the_service_alone(tmp_path) -> None:
    requests = batch()
    with api_client(served(tmp_path, "alone", 0), "plan") as client:
        alone = client.post("/plan/batch", json={"requests": requests})
        assert client.get("/readyz").json()["planner_processes"] == {
            "configured": 0,
            "running": 0,
            "lost": 0,
        }
    assert alone.status_code == 200, alone.text[:300]
    with api_client(served(tmp_path, "workers", 1), "plan") as client:
        first = client.post("/plan/batch", json={"requests": requests})  # starts them
        pool = started(client)
        again = client.post("/plan/batch", json={"requests": requests})
        planned = sum(worker.chunks for worker in pool.workers)
        readiness = client.get("/readyz").json()
    # Both services trained their own tiny models: the same seed, so the same weights.
    assert first.content == alone.content
    assert again.content == alone.content
    assert planned >= 1  # a chunk of the second batch went to the planner process
    assert readiness["planner_processes"] == {"configured": 1, "running": 1, "lost": 0}
    errors = [r["index"] for r in again.json()["results"] if "error" in r]
    assert errors == [
        i for i, r in enumerate(requests) if r["scene"]["objects"][0]["class"] == "mug"
    ]
    assert len(errors) == 3


def test_a_lost_planner_process_costs_no_answer_and_is_replaced(tmp_path, monkeypatch) -> None:
    requests = batch()
    with api_client(served(tmp_path, "alone", 0), "plan") as client:
        alone = client.post("/plan/batch", json={"requests": requests}).content
    with api_client(served(tmp_path, "workers", 1), "plan") as client:
        client.post("/plan/batch", json={"requests": requests})
        pool = started(client)
        client.post("/plan/batch", json={"requests": requests})  # it holds the models now
        victim = pool.workers[0].pid
        os.kill(victim, signal.SIGKILL)
        answer = client.post("/plan/batch", json={"requests": requests})
        assert answer.status_code == 200
        assert answer.content == alone
        assert client.get("/readyz").json()["planner_processes"]["lost"] == 1
        monkeypatch.setattr(plan_workers, "RESTART_SECONDS", 0.0)
        client.post("/plan/batch", json={"requests": requests})  # starts a new one
        pool = started(client)
        assert [w.pid for w in pool.workers] != [victim]
        assert client.post("/plan/batch", json={"requests": requests}).content == alone
        assert client.get("/readyz").json()["planner_processes"]["running"] == 1


def test_planner_processes_stop_with_the_service(tmp_path) -> None:
    with api_client(served(tmp_path, "workers", 1), "plan") as client:
        client.post("/plan/batch", json={"requests": batch()})
        processes = [worker.process for worker in started(client).workers]
    assert processes and all(p.poll() is not None for p in processes)


def test_planner_processes_plan_with_the_model_the_service_activates(tmp_path) -> None:
    requests = [{**body, "decoder": "aog"} for body in batch()]
    alone_settings = served(tmp_path, "alone", 0)
    register_model(alone_settings, "aog_lstm", seed=7)  # as the other service will
    with api_client(alone_settings, "plan") as client:
        alone = client.post("/plan/batch", json={"requests": requests}).json()["results"]
    settings = served(tmp_path, "workers", 1)
    with api_client(settings, "plan") as client:
        client.post("/plan/batch", json={"requests": requests})
        pool = started(client)
        before = client.post("/plan/batch", json={"requests": requests}).json()["results"]
        # Another AOG-LSTM (another seed: other weights), activated as a training job does.
        version = register_model(settings, "aog_lstm", seed=7)
        client.app.state.models.refresh()
        chunks = sum(worker.chunks for worker in pool.workers)
        after = client.post("/plan/batch", json={"requests": requests}).json()["results"]
        assert sum(worker.chunks for worker in pool.workers) > chunks
    assert {r["model"]["version"] for r in before if "model" in r} == {version - 1}
    assert {r["model"]["version"] for r in after if "model" in r} == {version}
    assert after == alone
    assert after != before  # the new weights plan some scene otherwise


def _started_worker() -> plan_workers.PlanWorker:
    worker = plan_workers.PlanWorker(1)
    worker.start(plan_workers.START_TIMEOUT)
    return worker


def _tiny_models() -> tuple[plan_workers.ModelSet, list, dict]:
    """A set of tiny models as a worker gets them, rows of one scene, what the model says."""
    from api_helpers import tiny_aog_lstm

    from ml.checkpoint import checkpoint_bytes
    from ml.encode.scene_json import SceneReader
    from ml.encode.scenes import SceneEncoder

    domain = load_household()
    aog = tiny_aog_lstm(domain)
    models = plan_workers.ModelSet.of((None, aog), (None, checkpoint_bytes(aog, domain=domain)))
    rows = SceneReader(SceneEncoder(domain.vocabulary)).rows(PLAN_BODY["scene"])
    return (
        models,
        [(PLAN_BODY["task"], rows.placed, rows.agent)],
        {"kind": "aog_lstm", "version": 1},
    )


def test_a_chunk_a_process_fails_plans_here_and_the_process_stays() -> None:
    models, rows, model = _tiny_models()
    junk = plan_workers.ModelSet.of((None, object()), (None, b"not a checkpoint"))

    async def scenario() -> tuple[list, list, int, bool]:
        pool = plan_workers.PlanWorkers(1)
        worker = _started_worker()
        pool.workers.append(worker)
        try:

            async def local() -> list:
                return ["planned here"]

            failed = await pool.run(local, lambda w: w.plan(junk, "aog", model, rows, 1))
            planned = await pool.run(local, lambda w: w.plan(models, "aog", model, rows, 1))
            return failed, planned, pool.lost, worker in pool.workers
        finally:
            await pool.stop()

    failed, planned, lost, kept = run(scenario())
    assert failed == ["planned here"]  # the worker could not load junk: the chunk came here
    assert kept and lost == 0  # and the worker stayed, in step: it planned the next chunk
    assert len(planned) == 1 and planned[0]["model"] == model and planned[0]["plan"]


def test_a_hung_process_is_given_up_and_its_chunk_plans_here(monkeypatch) -> None:
    models, rows, model = _tiny_models()
    monkeypatch.setattr(plan_workers, "CHUNK_TIMEOUT", 1.0)

    async def scenario() -> tuple[list, int, int | None]:
        pool = plan_workers.PlanWorkers(1)
        worker = _started_worker()
        pool.workers.append(worker)
        os.kill(worker.pid, signal.SIGSTOP)  # alive, but answers nothing
        try:

            async def local() -> list:
                return ["planned here"]

            answer = await pool.run(local, lambda w: w.plan(models, "aog", model, rows, 1))
            return answer, pool.lost, len(pool.workers)
        finally:
            await pool.stop()
            assert worker.process.poll() is not None  # stopped, hung or not

    answer, lost, running = run(scenario())
    assert answer == ["planned here"] and lost == 1 and running == 0


def test_stopping_while_a_process_starts_leaves_none_running() -> None:
    async def scenario() -> list:
        pool = plan_workers.PlanWorkers(2)
        pool.start()
        for _ in range(500):  # until the first process runs (it then imports torch)
            booting = pool._booting
            if booting is not None and booting.process is not None:
                break
            await asyncio.sleep(0.01)
        await pool.stop()
        return [booting, *pool.workers]

    booting, *rest = run(scenario())
    assert booting is not None and booting.process is not None
    assert booting.process.poll() is not None  # killed mid-start
    assert rest == []  # and no next one began


def test_the_number_of_planner_processes_is_a_setting(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("AOGPLAN_PLAN_WORKERS", raising=False)
    cores = len(os.sched_getaffinity(0))
    assert Settings(data_dir=tmp_path).plan_workers == min(4, cores - 1)
    assert Settings(data_dir=tmp_path, plan_workers=0).plan_workers == 0
    with pytest.raises(ValueError, match="plan_workers"):
        Settings(data_dir=tmp_path, plan_workers=-1)
