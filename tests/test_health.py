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
    settings = make_settings(tmp_path)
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
