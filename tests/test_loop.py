"""The teaching loop through the product: the demo's first start enqueues the pipeline
(only with `auto_pipeline`, which only `serve --demo` sets), reviews train both models with
more weight, "retrain with my reviews" runs the pipeline, and the dashboard shows what it
changed on val. Real HTTP on a SQLite file, real jobs run by a worker on tiny models."""

from __future__ import annotations

import pytest
from api_helpers import api_client, make_settings
from factories import make_dataset
from test_jobs import TINY_ACTION, TINY_AOG

from app.db import get_database
from app.jobs.data import REVIEW_WEIGHT, training_data
from app.jobs.worker import Worker
from app.storage.domain import current_domain
from ml.household import load_household


def pipelines(client) -> list[dict]:
    return [j for j in client.get("/api/jobs").json()["data"] if j["kind"] == "pipeline"]


@pytest.fixture
def data_settings(tmp_path):
    settings = make_settings(tmp_path)
    with api_client(settings):  # migrates and installs the domain
        pass
    database = get_database(settings)
    with database.transaction() as session:
        make_dataset(session, current_domain(session))
    return settings


def test_only_the_demo_setting_starts_a_pipeline_and_only_once(data_settings) -> None:
    with api_client(data_settings) as client:
        assert pipelines(client) == [], "a server without auto_pipeline never trains by itself"
    demo = data_settings.model_copy(update={"auto_pipeline": True})
    with api_client(demo) as client:
        started = pipelines(client)
        assert len(started) == 1 and started[0]["state"] == "queued"
        assert started[0]["created_by"] == "auto (first start)"
        assert "pipeline" in client.get("/").text  # the dashboard follows it
    with api_client(demo) as client:  # a second start: it was enqueued already
        assert len(pipelines(client)) == 1


def test_the_serve_command_turns_it_on_for_the_demo_only() -> None:
    from app.cli.serve import demo_settings

    assert demo_settings(demo=True).auto_pipeline is True
    assert demo_settings(demo=False).auto_pipeline is False


@pytest.mark.slow
def test_reviews_train_both_models_and_retraining_shows_before_and_after(data_settings) -> None:
    settings = data_settings
    database = get_database(settings)
    tiny = {
        "aog_config": {**TINY_AOG, "epochs": 2},
        "action_config": {**TINY_ACTION, "epochs": 2},
        "committee": 1,
    }
    with api_client(settings) as client:
        first = client.post("/api/jobs", json={"kind": "pipeline", "params": tiny}).json()
        Worker(settings, database=database).run_once()
        assert client.get(f"/api/jobs/{first['id']}").json()["state"] == "succeeded"
        queue = client.get("/api/samples").json()["data"]
        assert queue and all(s["reasons"] for s in queue)
        accepted, corrected = queue[0], queue[1]
        assert (
            client.post(
                f"/api/samples/{accepted['id']}/review", json={"action": "accept"}
            ).status_code
            == 200
        )
        parses = load_household().task(corrected["task"]).aog.parses()
        other = next(p for p in parses if list(p) != corrected["choices"])
        fixed = client.post(
            f"/api/samples/{corrected['id']}/review",
            json={"action": "correct", "choices": list(other)},
        )
        assert fixed.status_code == 200, fixed.text
        annotation_id = fixed.json()["annotation_id"]
        with database.transaction(readonly=True) as session:
            data = training_data(session, current_domain(session))
        ids = [s.sample_id for s in data.annotated]
        assert ids.count(f"sample:{accepted['id']}") == REVIEW_WEIGHT
        assert ids.count(f"annotation:{annotation_id}") == REVIEW_WEIGHT
        page = client.get("/").text
        assert "2 reviews since the last training" in page
        assert "Retrain with my reviews" in page

        second = client.post("/api/jobs", json={"kind": "pipeline", "params": tiny}).json()
        Worker(settings, database=database).run_once()
        done = client.get(f"/api/jobs/{second['id']}").json()
        assert done["state"] == "succeeded", done.get("error")
        loop = done["result"]["loop"]
        assert loop["before"]["versions"] == {"action_lstm": 1, "aog_lstm": 1}
        assert loop["after"]["versions"] == {"action_lstm": 2, "aog_lstm": 2}
        assert sum(loop["after"]["reviews"].values()) == 2
        page = client.get("/").text
        assert "What the last loop changed on val" in page
        assert "0 reviews since the last training" in page
