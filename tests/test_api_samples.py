"""/api/samples: generated samples most uncertain first, filters, and review (accept, correct
with choices that become an annotation, reject; a second review needs the version read)."""

from __future__ import annotations

import pytest
from api_helpers import CUP_AND_POT, api_client, make_settings, register_model

from app import registry
from app.db import get_database
from app.storage.domain import current_version, get_task
from app.storage.samples import replace_pending
from ml.domain.aog import plan_strings
from ml.household import load_household

AOG = load_household().task("pour_water").aog


@pytest.fixture
def settings(tmp_path):
    return make_settings(tmp_path)


@pytest.fixture
def client(settings):
    with api_client(settings) as client:
        yield client


def add_samples(client, settings, uncertainties, *, task="pour_water", model_version=None):
    """One scene per uncertainty, each with a pending generated sample (the first parse)."""
    choices = AOG.parses()[0] if task == "pour_water" else [1]
    rows = []
    for u in uncertainties:
        scene = client.post("/api/scenes", json={"objects": CUP_AND_POT["objects"]}).json()
        rows.append((scene["id"], u))
    with get_database(settings).transaction() as session:
        task_row = get_task(session, task)
        version = current_version(session, task_row)
        model = registry.get_version(session, "aog_lstm", model_version) if model_version else None
        replace_pending(
            session,
            [
                {
                    "scene_id": scene_id,
                    "task_id": task_row.id,
                    "task_version_id": version.id,
                    "choices": choices,
                    "distributions": [[0.6, 0.4]] * len(choices),
                    "plan": ["task_fail(task_fail)"] if choices == [1] else [],
                    "feasible": choices != [1],
                    "uncertainty": u,
                }
                for scene_id, u in rows
            ],
            job_id=None,
            model_version=model,
        )
    return [scene_id for scene_id, _ in rows]


def test_samples_come_most_uncertain_first_with_filters(client, settings) -> None:
    add_samples(client, settings, [0.1, 0.6, 0.3])
    add_samples(client, settings, [0.5], task="make_tea")
    page = client.get("/api/samples").json()
    assert page["count"] == 4
    assert [s["uncertainty"] for s in page["data"]] == [0.6, 0.5, 0.3, 0.1]
    tea = client.get("/api/samples", params={"task": "make_tea"}).json()
    assert tea["count"] == 1 and tea["data"][0]["task"] == "make_tea"
    top = client.get("/api/samples", params={"limit": 1, "offset": 1}).json()["data"]
    assert [s["uncertainty"] for s in top] == [0.5]
    assert client.get("/api/samples", params={"review_state": "accepted"}).json()["count"] == 0
    bad = client.get("/api/samples", params={"review_state": "maybe"})
    assert bad.status_code == 422
    assert "pending" in bad.json()["error"]["fields"][0]["allowed"]


def test_filter_by_the_model_that_generated_them(client, settings) -> None:
    version = register_model(settings, "aog_lstm")
    add_samples(client, settings, [0.2], model_version=version)
    add_samples(client, settings, [0.4])
    page = client.get("/api/samples", params={"model": version}).json()
    assert page["count"] == 1 and page["data"][0]["uncertainty"] == 0.2
    assert client.get("/api/samples", params={"model": 99}).status_code == 404


def test_accept_and_reject_then_counts_change(client, settings) -> None:
    add_samples(client, settings, [0.9, 0.8])
    first, second = client.get("/api/samples").json()["data"]
    accepted = client.post(f"/api/samples/{first['id']}/review", json={"action": "accept"})
    assert accepted.status_code == 200, accepted.text
    assert accepted.json()["review_state"] == "accepted" and accepted.json()["annotation"] is None
    rejected = client.post(
        f"/api/samples/{second['id']}/review", json={"action": "reject", "reviewer": "rita"}
    )
    assert rejected.json()["review_state"] == "rejected" and rejected.json()["reviewer"] == "rita"
    assert client.get("/api/samples", params={"review_state": "pending"}).json()["count"] == 0
    assert client.get("/api/samples", params={"review_state": "accepted"}).json()["count"] == 1


def test_a_correction_becomes_an_annotation_with_its_plan(client, settings) -> None:
    (scene_id,) = add_samples(client, settings, [0.7])
    sample = client.get("/api/samples").json()["data"][0]
    right = AOG.parses()[5]
    response = client.post(
        f"/api/samples/{sample['id']}/review", json={"action": "correct", "choices": right}
    )
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["review_state"] == "corrected"
    annotation = body["annotation"]
    assert annotation["choices"] == right and annotation["source"] == "review"
    assert annotation["plan"] == plan_strings(AOG.plan(right))
    listed = client.get("/api/annotations", params={"scene_id": scene_id}).json()
    assert listed["count"] == 1


def test_a_correction_is_validated_against_the_aog(client, settings) -> None:
    add_samples(client, settings, [0.7])
    sample = client.get("/api/samples").json()["data"][0]
    bad = client.post(
        f"/api/samples/{sample['id']}/review", json={"action": "correct", "choices": [0, 3]}
    )
    assert bad.status_code == 422 and "allowed" in bad.json()["error"]["message"]
    missing = client.post(f"/api/samples/{sample['id']}/review", json={"action": "correct"})
    assert missing.status_code == 422
    unknown = client.post(f"/api/samples/{sample['id']}/review", json={"action": "approve"})
    assert unknown.status_code == 422
    assert "accept" in unknown.json()["error"]["fields"][0]["allowed"]


def test_a_second_review_needs_the_version_it_read(client, settings) -> None:
    add_samples(client, settings, [0.7])
    sample = client.get("/api/samples").json()["data"][0]
    first = client.post(f"/api/samples/{sample['id']}/review", json={"action": "accept"}).json()
    late = client.post(f"/api/samples/{sample['id']}/review", json={"action": "reject"})
    assert late.status_code == 409
    assert late.json()["error"]["detail"]["current"]["sample"]["review_state"] == "accepted"
    redo = client.post(
        f"/api/samples/{sample['id']}/review",
        json={"action": "reject", "version": first["version"]},
    )
    assert redo.status_code == 200 and redo.json()["review_state"] == "rejected"


def test_unknown_sample_is_404(client) -> None:
    assert client.get("/api/samples/777").status_code == 404
    assert client.post("/api/samples/777/review", json={"action": "accept"}).status_code == 404
