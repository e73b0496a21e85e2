"""/api/jobs: create (one active per kind), list, get with progress and log, cancel; and the
whole loop: POST /api/jobs {"kind": "pipeline"} trains in the service's worker,
then POST /plan answers with the models it produced."""

from __future__ import annotations

import time

import pytest
from api_helpers import (
    PLAN_BODY,
    api_client,
    api_key,
    make_settings,
    tiny_action_config,
    tiny_aog_config,
    wait_until,
)

from app.db import get_database
from app.jobs import JOB_KINDS, queue
from app.schemas import JobKind


@pytest.fixture
def settings(tmp_path):
    return make_settings(tmp_path)


@pytest.fixture
def client(settings):
    with api_client(settings) as client:
        yield client


def test_the_schema_knows_every_job_kind() -> None:
    assert set(JobKind.__args__) == set(JOB_KINDS)


def test_create_list_get(client) -> None:
    response = client.post("/api/jobs", json={"kind": "train_aog_lstm", "params": {"seed": 3}})
    assert response.status_code == 201, response.text
    job = response.json()
    assert job["state"] == "queued" and job["params"]["seed"] == 3
    assert job["fraction"] is None and job["eta_s"] is None
    listed = client.get("/api/jobs").json()
    assert listed["count"] == 1 and listed["data"][0]["id"] == job["id"]
    assert client.get("/api/jobs", params={"state": "running"}).json()["count"] == 0
    got = client.get(f"/api/jobs/{job['id']}").json()
    assert got["kind"] == "train_aog_lstm" and got["log"] == []


def test_one_active_job_per_kind_unless_asked(client) -> None:
    first = client.post("/api/jobs", json={"kind": "pipeline"}).json()
    second = client.post("/api/jobs", json={"kind": "pipeline"})
    assert second.status_code == 409
    error = second.json()["error"]
    assert f"job {first['id']}" in error["message"]
    assert error["detail"]["job"]["id"] == first["id"]
    parallel = client.post("/api/jobs", json={"kind": "pipeline", "allow_parallel": True})
    assert parallel.status_code == 201


def test_bad_kind_and_params_are_named(client) -> None:
    response = client.post("/api/jobs", json={"kind": "train_everything"})
    assert response.status_code == 422
    field = response.json()["error"]["fields"][0]
    assert field["loc"] == ["body", "kind"] and "pipeline" in field["allowed"]
    response = client.post("/api/jobs", json={"kind": "train_aog_lstm", "params": {"epochs": 3}})
    assert response.status_code == 422
    message = response.json()["error"]["message"]
    assert "epochs" in message and "config" in message  # names the bad one and the known ones
    bad_filter = client.get("/api/jobs", params={"state": "sleeping"})
    assert bad_filter.status_code == 422
    assert "queued" in bad_filter.json()["error"]["fields"][0]["allowed"]


def test_progress_eta_and_log_of_a_running_job(client, settings) -> None:
    job = client.post("/api/jobs", json={"kind": "train_aog_lstm"}).json()
    database = get_database(settings)
    held = queue.claim(database, "test-worker", lease_seconds=30)
    assert held is not None and held.job_id == job["id"]
    time.sleep(0.05)
    queue.record_progress(database, held, step=5, total=20, loss=0.7, stage="train")
    queue.append_log(database, held, "epoch 5 of 20")
    got = client.get(f"/api/jobs/{job['id']}").json()
    assert got["state"] == "running" and got["worker_id"] == "test-worker"
    assert got["progress"]["step"] == 5 and got["progress"]["loss"] == 0.7
    assert got["fraction"] == 0.25
    assert got["elapsed_s"] > 0 and got["eta_s"] == pytest.approx(3 * got["elapsed_s"], rel=0.5)
    messages = [line["message"] for line in got["log"]]
    assert "epoch 5 of 20" in messages
    after = got["log"][-1]["id"]
    assert client.get(f"/api/jobs/{job['id']}", params={"log_after": after}).json()["log"] == []


def test_cancel_queued_running_and_ended(client, settings) -> None:
    queued = client.post("/api/jobs", json={"kind": "evaluate"}).json()
    cancelled = client.post(f"/api/jobs/{queued['id']}/cancel")
    assert cancelled.status_code == 200 and cancelled.json()["state"] == "cancelled"
    again = client.post(f"/api/jobs/{queued['id']}/cancel")
    assert again.status_code == 409 and "already ended" in again.json()["error"]["message"]
    running = client.post("/api/jobs", json={"kind": "train_aog_lstm"}).json()
    queue.claim(get_database(settings), "w", lease_seconds=30)
    response = client.post(f"/api/jobs/{running['id']}/cancel").json()
    assert response["state"] == "running" and response["cancel_requested"] is True


def test_unknown_job_is_404(client) -> None:
    assert client.get("/api/jobs/4242").status_code == 404
    assert client.post("/api/jobs/4242/cancel").status_code == 404


@pytest.mark.slow
def test_a_pipeline_job_trains_in_the_service_then_plan_answers(tmp_path) -> None:
    from factories import make_dataset

    from ml.household import load_household

    settings = make_settings(
        tmp_path, worker_in_process=True, job_poll_seconds=0.1, job_heartbeat_seconds=0.5
    )
    with api_client(settings) as client:
        with get_database(settings).transaction() as session:
            make_dataset(session, load_household(), per_task=3, val_per_task=1, pool_per_task=1)
        assert client.post("/plan", json=PLAN_BODY).status_code == 503
        params = {
            "aog_config": tiny_aog_config(),
            "action_config": tiny_action_config(),
            "evaluate_splits": ["val"],
        }
        job = client.post("/api/jobs", json={"kind": "pipeline", "params": params})
        assert job.status_code == 201, job.text

        def finished():
            body = client.get(f"/api/jobs/{job.json()['id']}").json()
            return body if body["state"] not in ("queued", "running") else None

        body = wait_until(finished, timeout=240, interval=0.5)
        assert body["state"] == "succeeded", (body["error"], body["log"][-5:])
        assert body["fraction"] == 1.0 or body["progress"].get("step") is not None
        models = client.get("/api/models").json()["data"]
        assert {m["kind"] for m in models if m["active"]} == {"aog_lstm", "action_lstm"}
        plan_headers = api_key(settings, "plan")

        def planned():
            response = client.post("/plan", json=PLAN_BODY, headers=plan_headers)
            return response if response.status_code == 200 else None

        response = wait_until(planned, timeout=30)
        assert response.json()["model"]["kind"] == "action_lstm"
        assert client.get("/api/samples").json()["count"] > 0  # generation stored its samples
