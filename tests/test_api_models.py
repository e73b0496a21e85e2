"""/api/models: versions with metrics, activate and roll back; and a version activated while
POST /plan requests are being served is picked up without one failed request."""

from __future__ import annotations

import asyncio

import pytest
from api_helpers import (
    PLAN_BODY,
    api_client,
    api_key,
    make_settings,
    prepare_database,
    register_model,
    run,
    serving,
    wait_until,
)

from app.db import get_database
from app.main import create_app
from app.models import ModelVersion


@pytest.fixture
def settings(tmp_path):
    settings = make_settings(tmp_path)
    prepare_database(settings)
    return settings


def test_list_and_get_with_metrics(settings) -> None:
    register_model(settings, "action_lstm")
    register_model(settings, "action_lstm", activate=False, seed=1)
    register_model(settings, "aog_lstm")
    with api_client(settings) as client:
        listed = client.get("/api/models").json()
        assert listed["count"] == 3
        by_key = {(m["kind"], m["version"]): m for m in listed["data"]}
        assert by_key[("action_lstm", 1)]["active"] and by_key[("action_lstm", 1)]["loaded"]
        assert not by_key[("action_lstm", 2)]["active"]
        assert "checkpoint" not in by_key[("action_lstm", 1)]  # no server paths in responses
        only = client.get("/api/models", params={"kind": "aog_lstm"}).json()
        assert [m["kind"] for m in only["data"]] == ["aog_lstm"]
        detail = client.get("/api/models/action_lstm/1").json()
        assert detail["metrics"]["test"]["sequence_accuracy"] == 0.4
        assert detail["history"] == [{"epoch": 1, "loss": 1.0}]
        assert detail["config"]["architecture"]["hidden"] == 16
        assert client.get("/api/models/action_lstm/9").status_code == 404
        bad = client.get("/api/models/transformer/1")
        assert bad.status_code == 422 and "aog_lstm" in bad.json()["error"]["fields"][0]["allowed"]


def test_activate_and_roll_back(settings) -> None:
    register_model(settings, "action_lstm")
    register_model(settings, "action_lstm", activate=False, infeasible=True)
    with api_client(settings) as client:
        plan_headers = api_key(settings, "plan")
        response = client.post("/api/models/action_lstm/2/activate")
        assert response.status_code == 200, response.text
        assert response.json()["active"] is True
        wait_until(lambda: client.get("/api/models/action_lstm/2").json()["loaded"])
        answer = client.post("/plan", json=PLAN_BODY, headers=plan_headers).json()
        assert answer["model"]["version"] == 2 and answer["feasible"] is False
        back = client.post("/api/models/action_lstm/rollback")
        assert back.status_code == 200 and back.json()["version"] == 1
        wait_until(lambda: client.get("/api/models/action_lstm/1").json()["loaded"])
        answer = client.post("/plan", json=PLAN_BODY, headers=plan_headers).json()
        assert answer["model"]["version"] == 1
        assert client.post("/api/models/aog_lstm/rollback").status_code == 409


def test_a_corrupt_checkpoint_is_not_activated(settings) -> None:
    from app.models import Blob

    register_model(settings, "action_lstm")
    register_model(settings, "action_lstm", activate=False, seed=1)
    with get_database(settings).transaction() as session:
        row = session.query(ModelVersion).filter_by(kind="action_lstm", version=2).one()
        # Damaged where every machine reads it (the local file is only a cache).
        session.query(Blob).filter_by(sha256=row.checksum).update({"data": b"not a checkpoint"})
    with api_client(settings) as client:
        response = client.post("/api/models/action_lstm/2/activate")
        assert response.status_code == 409
        assert "checksum" in response.json()["error"]["message"]
        assert client.get("/api/models/action_lstm/1").json()["active"] is True


def test_activation_while_plan_requests_are_served(settings) -> None:
    register_model(settings, "action_lstm")
    register_model(settings, "action_lstm", activate=False, infeasible=True)
    app = create_app(settings)
    plan_headers = api_key(settings, "plan")
    admin_headers = api_key(settings, "api")

    async def main() -> list[tuple[int, int | None]]:
        seen: list[tuple[int, int | None]] = []
        stop = asyncio.Event()

        async def client_loop(client) -> None:
            while not stop.is_set():
                response = await client.post("/plan", json=PLAN_BODY, headers=plan_headers)
                ok = response.status_code == 200
                seen.append(
                    (response.status_code, response.json()["model"]["version"] if ok else None)
                )

        async with serving(app) as client:
            loops = [asyncio.create_task(client_loop(client)) for _ in range(8)]
            while len(seen) < 40:
                await asyncio.sleep(0.01)
            activated = await client.post(
                "/api/models/action_lstm/2/activate", headers=admin_headers
            )
            assert activated.status_code == 200, activated.text
            mark = len(seen)
            for _ in range(1000):  # until v2 answers and a few more requests went through it
                if sum(1 for _, v in seen[mark:] if v == 2) >= 40:
                    break
                await asyncio.sleep(0.01)
            stop.set()
            await asyncio.gather(*loops)
        return seen

    seen = run(main())
    assert {status for status, _ in seen} == {200}, "no request failed during the swap"
    versions = [v for _, v in seen]
    assert versions[0] == 1 and versions[-1] == 2
    first_new = versions.index(2)
    # Once the new version answered, the old one never did again (in completion order).
    assert all(v == 2 for v in versions[first_new:])
