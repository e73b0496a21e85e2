"""The review queue's ranking through the product: annotations and generated samples stored
over real HTTP on a SQLite file, the real score_samples job run by a worker, then
GET /api/samples?rank=... and the review page.

The scenario is the one uncertainty misses: the AOG-LSTM labels a scene whose bowl is full
(a state no annotation of the task shows) as feasible, confidently; a correct sample of an
ordinary scene is more uncertain. The default ranking must put the mistake first, say why,
and `rank=uncertainty` still gives the old order.
"""

from __future__ import annotations

import pytest
from api_helpers import api_client, make_settings

from app.db import get_database
from app.jobs.worker import Worker
from app.storage.domain import current_version, get_task
from app.storage.samples import replace_pending
from ml.domain.aog import plan_strings
from ml.domain.scene import Scene
from ml.household import load_household
from ml.household.oracle import annotate

TASK = "pour_cup_into_bowl"
DOMAIN = load_household()


def bowl_scene(bowl: str, x: float) -> dict:
    return {
        "objects": [
            {"class": "cup", "bbox": [x, 0.50, 0.06, 0.08], "attributes": {"content": "water"}},
            {"class": "bowl", "bbox": [0.60, 0.30, 0.09, 0.06], "attributes": {"content": bowl}},
        ],
        "agent": {"x": 0.5, "y": 1.0},
    }


def oracle_choices(scene: dict) -> list[int]:
    return list(annotate(DOMAIN.task(TASK), Scene.from_dict(scene, DOMAIN.vocabulary)).choices)


@pytest.fixture
def settings(tmp_path):
    return make_settings(tmp_path)


@pytest.fixture
def client(settings):
    with api_client(settings) as client:
        yield client


def add_generated(client, settings, scene: dict, choices: list[int], uncertainty: float) -> int:
    scene_id = client.post("/api/scenes", json={**scene, "split": "pool", "task": TASK}).json()[
        "id"
    ]
    aog = DOMAIN.task(TASK).aog
    with get_database(settings).transaction() as session:
        task = get_task(session, TASK)
        replace_pending(
            session,
            [
                {
                    "scene_id": scene_id,
                    "task_id": task.id,
                    "task_version_id": current_version(session, task).id,
                    "choices": choices,
                    "distributions": [[1.0 - uncertainty, uncertainty]] * len(choices),
                    "plan": plan_strings(aog.plan(choices)),
                    "feasible": choices[0] == 0,
                    "uncertainty": uncertainty,
                }
            ],
            job_id=None,
            model_version=None,
        )
    return scene_id


def run_scoring(client, settings) -> dict:
    job = client.post("/api/jobs", json={"kind": "score_samples", "params": {"committee": 0}})
    assert job.status_code in (200, 201, 202), job.text
    assert Worker(settings, database=get_database(settings)).run_once()
    done = client.get(f"/api/jobs/{job.json()['id']}").json()
    assert done["state"] == "succeeded", done
    return done["result"]


def test_a_confident_mistake_no_annotation_covers_comes_before_a_confident_right_one(
    client, settings
) -> None:
    for x in (0.10, 0.20, 0.30):  # annotations: every bowl is empty
        scene = bowl_scene("empty", x)
        scene_id = client.post("/api/scenes", json={**scene, "split": "train", "task": TASK})
        made = client.post(
            "/api/annotations",
            json={
                "scene_id": scene_id.json()["id"],
                "task": TASK,
                "choices": oracle_choices(scene),
            },
        )
        assert made.status_code in (200, 201), made.text
    feasible = oracle_choices(bowl_scene("empty", 0.15))
    full = bowl_scene("water", 0.15)
    assert oracle_choices(full) != feasible, "a full bowl makes the task infeasible"
    # The mistake: the full bowl's scene parsed as feasible, and confidently.
    wrong_scene = add_generated(client, settings, full, feasible, uncertainty=0.01)
    right_scene = add_generated(client, settings, bowl_scene("empty", 0.25), feasible, 0.05)

    result = run_scoring(client, settings)
    assert result["samples"] == 2 and result["novel"] == 1 and result["student"] is None
    assert result["new_decisions"] == 1

    queue = client.get("/api/samples").json()["data"]
    assert [s["scene_id"] for s in queue] == [wrong_scene, right_scene]
    assert queue[0]["reasons"][0] == (
        f"the plan uses the bowl, but no annotation of {TASK} has a bowl with content water"
    )
    # The root or-node decided feasibility in a state no annotation decided it in.
    assert queue[0]["reasons"][1] == (
        f"no annotation of {TASK} decides Task in this state "
        "(the nearest differs in: a bowl with content water)"
    )
    assert queue[0]["scores"]["coverage"] == 1.0 and queue[1]["scores"]["coverage"] == 0.0
    assert queue[0]["scores"]["priority"] > queue[1]["scores"]["priority"]
    # The paper's order is still there on request: the more uncertain first.
    by_uncertainty = client.get("/api/samples", params={"rank": "uncertainty"}).json()["data"]
    assert [s["scene_id"] for s in by_uncertainty] == [right_scene, wrong_scene]
    coverage = client.get("/api/samples", params={"rank": "coverage"}).json()["data"]
    assert coverage[0]["scene_id"] == wrong_scene
    shuffled = client.get("/api/samples", params={"rank": "random"}).json()
    assert shuffled["count"] == 2

    # The review page shows the reason next to the sample.
    page = client.get("/review")
    assert page.status_code == 200
    assert "no annotation of pour_cup_into_bowl has a bowl with content water" in page.text
    assert "decides Task in this state" in page.text
    assert client.get("/review", params={"rank": "uncertainty"}).status_code == 200


def test_a_correction_covers_the_state_it_shows_for_the_samples_still_pending(
    client, settings
) -> None:
    scene = bowl_scene("empty", 0.10)
    scene_id = client.post("/api/scenes", json={**scene, "split": "train", "task": TASK})
    made = client.post(
        "/api/annotations",
        json={"scene_id": scene_id.json()["id"], "task": TASK, "choices": oracle_choices(scene)},
    )
    assert made.status_code in (200, 201), made.text
    feasible = oracle_choices(scene)
    first, second = bowl_scene("water", 0.15), bowl_scene("water", 0.25)
    add_generated(client, settings, first, feasible, uncertainty=0.01)
    add_generated(client, settings, second, feasible, uncertainty=0.01)
    run_scoring(client, settings)
    queue = client.get("/api/samples").json()["data"]
    assert all(s["scores"]["coverage"] == 1.0 for s in queue)

    # The reviewer corrects one: the full bowl makes the task infeasible.
    fixed = client.post(
        f"/api/samples/{queue[0]['id']}/review",
        json={"action": "correct", "choices": oracle_choices(first)},
    )
    assert fixed.status_code == 200, fixed.text
    result = run_scoring(client, settings)
    assert result["samples"] == 1 and result["novel"] == 0
    [left] = client.get("/api/samples", params={"review_state": "pending"}).json()["data"]
    assert left["scores"]["coverage"] == 0.0
    # The root's decision in this state is annotated now; the or-nodes inside the plan (that
    # the correction's task_fail never reached) still were not, and say so.
    assert not any(r.startswith("the plan uses") or "decides Task" in r for r in left["reasons"])
    assert any(r.startswith(f"no annotation of {TASK} decides ") for r in left["reasons"])


def test_an_unknown_ranking_is_a_422_naming_the_allowed_ones(client) -> None:
    bad = client.get("/api/samples", params={"rank": "loudest"})
    assert bad.status_code == 422
    field = bad.json()["error"]["fields"][0]
    assert field["allowed"] == ["priority", "uncertainty", "disagreement", "coverage", "random"]
    page = client.get("/review", params={"rank": "loudest"})
    assert page.status_code == 200 and "unknown order &#39;loudest&#39;" in page.text
