"""GET /healthz (alive) and GET /readyz (database reachable, active models loaded)."""

from __future__ import annotations

import httpx
from api_helpers import make_settings, prepare_database, register_model, uvicorn_server
from fastapi.testclient import TestClient

from app.db import Database
from app.main import create_app


def test_healthz_needs_nothing(tmp_path) -> None:
    with TestClient(create_app(make_settings(tmp_path))) as client:
        response = client.get("/healthz")
    assert response.status_code == 200 and response.json() == {"status": "ok"}


def test_readyz_says_which_model_is_missing(tmp_path) -> None:
    settings = make_settings(tmp_path)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    with TestClient(create_app(settings)) as client:
        response = client.get("/readyz")
    assert response.status_code == 503
    body = response.json()
    assert body["database"] is True and body["ready"] is False
    assert body["models"] == {"aog_lstm": None, "action_lstm": 1}
    assert any("aog_lstm" in p for p in body["problems"])


def test_readyz_is_ready_with_both_models(tmp_path) -> None:
    settings = make_settings(tmp_path, plan_workers=2)
    prepare_database(settings)
    register_model(settings, "action_lstm")
    register_model(settings, "aog_lstm")
    with TestClient(create_app(settings)) as client:
        response = client.get("/readyz")
    assert response.status_code == 200, response.text
    assert response.json() == {
        "ready": True,
        "database": True,
        "models": {"aog_lstm": 1, "action_lstm": 1},
        "problems": [],
        # They start with the first bulk batch: none yet, and ready all the same.
        "planner_processes": {"configured": 2, "running": 0, "lost": 0},
    }


def test_readyz_reports_an_unreachable_database(tmp_path) -> None:
    settings = make_settings(tmp_path)
    with TestClient(create_app(settings)) as client:
        # A directory is no SQLite file: every connection fails, as with a lost database.
        (tmp_path / "not-a-db").mkdir()
        client.app.state.database = Database(f"sqlite:///{tmp_path / 'not-a-db'}")
        response = client.get("/readyz")
        assert response.status_code == 503
        body = response.json()
        assert body["database"] is False
        assert "database unreachable" in body["problems"][0]
        assert client.get("/healthz").status_code == 200  # alive, though not ready


def test_health_over_a_real_uvicorn_server(tmp_path) -> None:
    with uvicorn_server(make_settings(tmp_path)) as base:
        assert httpx.get(f"{base}/healthz", timeout=10).json() == {"status": "ok"}
        ready = httpx.get(f"{base}/readyz", timeout=10)
        assert ready.status_code == 503 and ready.json()["database"] is True


def test_aogplan_serve_runs_the_service_and_stops_on_sigterm(tmp_path) -> None:
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from api_helpers import free_port

    port = free_port()
    env = {
        **os.environ,
        "AOGPLAN_DATA_DIR": str(tmp_path),
        "AOGPLAN_ENVIRONMENT": "test",
        "AOGPLAN_WORKER_IN_PROCESS": "false",
    }
    aogplan = Path(sys.executable).with_name("aogplan")
    process = subprocess.Popen(
        [str(aogplan), "serve", "--port", str(port), "--log-level", "warning"],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            assert process.poll() is None, process.stdout.read()
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "aogplan serve did not answer within 60 s"
            time.sleep(0.2)
        tasks = httpx.get(f"http://127.0.0.1:{port}/openapi.json", timeout=5).json()
        assert "/plan" in tasks["paths"]
        assert (tmp_path / "aogplan.db").is_file()  # migrated on start, into the data dir
    finally:
        process.send_signal(signal.SIGTERM)
        output, _ = process.communicate(timeout=30)
    # uvicorn shuts down gracefully, then re-raises the signal so the exit status says why.
    assert process.returncode in (0, -signal.SIGTERM), output
    assert f"serving on http://127.0.0.1:{port}" in output


def test_aogplan_serve_refuses_a_bad_port(capsys) -> None:
    import pytest

    from app.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["serve", "--port", "70000"])
    assert exit_info.value.code == 2
    assert "port 70000 is outside 1..65535" in capsys.readouterr().err
