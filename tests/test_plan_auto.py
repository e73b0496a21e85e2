"""`decoder: "auto"`, the default of POST /plan: the model better on val answers (ties to the
Action-LSTM), the response names the decoder that did, and the Models page says why."""

from __future__ import annotations

from api_helpers import PLAN_BODY, api_client, make_settings, register_model, wait_until

from app import registry
from app.db import get_database

AUTO_BODY = {k: v for k, v in PLAN_BODY.items() if k != "decoder"}


def val(accuracy: float) -> dict:
    return {"val": {"sequence_accuracy": accuracy, "n": 240}}


def test_auto_serves_the_better_model_on_val_and_the_models_page_says_why(tmp_path) -> None:
    settings = make_settings(tmp_path)
    with api_client(settings) as client:
        register_model(settings, "action_lstm", metrics=val(0.90))
        register_model(settings, "aog_lstm", metrics=val(0.95))
        body = wait_until(
            lambda: (
                (r := client.post("/plan", json=AUTO_BODY).json())["model"]["kind"] == "aog_lstm"
                and r
            )
        )
        assert body["decoder"] == "aog"
        assert body["model"] == {"kind": "aog_lstm", "version": 1}
        # Asking for a decoder still gets that one.
        asked = client.post("/plan", json={**AUTO_BODY, "decoder": "constrained"}).json()
        assert asked["decoder"] == "constrained" and asked["model"]["kind"] == "action_lstm"
        batch = client.post("/plan/batch", json={"requests": [AUTO_BODY, PLAN_BODY]}).json()
        assert [r["decoder"] for r in batch["results"]] == ["aog", "constrained"]
        page = client.get("/models").text
        assert (
            "the AOG-LSTM&#39;s parse is better on val (95.0% vs the Action-LSTM&#39;s 90.0%)"
            in page
        )

        # The evaluate job records a better Action-LSTM: a tie now, which goes to it.
        with get_database(settings).transaction() as session:
            version = registry.get_version(session, "action_lstm", 1)
            registry.set_metrics(session, version.id, "val", {"sequence_accuracy": 0.95})
        body = wait_until(
            lambda: (
                (r := client.post("/plan", json=AUTO_BODY).json())["decoder"] == "constrained" and r
            )
        )
        assert body["model"] == {"kind": "action_lstm", "version": 1}
        assert "ties go to the Action-LSTM" in client.get("/models").text


def test_with_only_one_model_auto_serves_it(tmp_path) -> None:
    settings = make_settings(tmp_path)
    with api_client(settings) as client:
        none_yet = client.post("/plan", json=AUTO_BODY)
        assert none_yet.status_code == 503 and "pipeline" in none_yet.json()["error"]["message"]
        register_model(settings, "aog_lstm", metrics=val(0.5))
        body = wait_until(
            lambda: (r := client.post("/plan", json=AUTO_BODY)).status_code == 200 and r.json()
        )
        assert body["decoder"] == "aog" and body["model"]["kind"] == "aog_lstm"
        assert "only the AOG-LSTM is trained" in client.get("/models").text
