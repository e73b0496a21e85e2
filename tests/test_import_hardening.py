"""A JSONL import cannot stall the service: every list and string of a row has the API's bound,
and images are decoded before the import takes the write lock."""

from __future__ import annotations

import json

import pytest
from api_helpers import CUP_AND_POT, make_settings, prepare_database
from factories import write_benchmark
from fastapi.testclient import TestClient
from security_helpers import add_user, sign_in
from sqlalchemy import event, func, select

from app.main import create_app
from app.models import Scene
from app.storage.transfer import import_jsonl
from ml.household import load_household


def _good_row(domain, tmp_path) -> dict:  # type: ignore[no-untyped-def]
    (row,) = write_benchmark(tmp_path / "b", domain, per_split={"train": 1}, images=False)["train"]
    row.pop("image", None)
    return row


def test_every_list_and_string_of_an_import_row_is_bounded_like_the_api(
    settings, database, domain, tmp_path
):
    good = _good_row(domain, tmp_path)
    cup = {"class": "cup", "bbox": [0.1, 0.1, 0.1, 0.1]}
    attributes = {f"a{i}": "v" for i in range(17)}
    bad = {
        "plan": {"plan": ["move_to(cup)"] * 501, "choices": None},
        "choices": {"choices": [0] * 501, "plan": None},
        "scene.objects": {"scene": {"objects": [cup] * 65}},
        "scene.objects[0].attributes": {"scene": {"objects": [{**cup, "attributes": attributes}]}},
        "name": {"name": "n" * 301},
        "annotator": {"annotator": "a" * 201},
        "comment": {"comment": "c" * 2001},
        "id": {"id": "i" * 201},
        "source": {"source": "s" * 51},
        "task": {"task": "t" * 65},
        "image": {"image": "p" * 501},
    }
    lines = [
        json.dumps({**good, "id": f"bad-{i}", **change}) for i, change in enumerate(bad.values())
    ]
    report = import_jsonl(database, settings, lines)
    reasons = [r.reason for r in sorted(report.rejected, key=lambda r: r.row)]
    assert len(reasons) == len(bad), reasons
    for field, reason in zip(bad, reasons, strict=True):
        assert reason.startswith(f"{field}:"), (field, reason)
        assert "at most" in reason, (field, reason)
    with database.transaction(readonly=True) as session:
        assert session.scalar(select(func.count()).select_from(Scene)) == 0


@pytest.mark.timeout(60)
def test_a_300000_step_plan_is_refused_by_its_length(settings, database, domain, tmp_path):
    good = _good_row(domain, tmp_path)
    huge = {**good, "choices": None, "plan": ["move_to(cup)"] * 300_000}
    report = import_jsonl(database, settings, [json.dumps(huge), json.dumps(good)])
    assert report.created == 1 and report.annotations == 1
    [rejected] = report.rejected
    assert rejected.row == 1 and rejected.reason.startswith("plan: List should have at most 500")


def test_images_are_decoded_before_the_write_lock_is_taken(settings, database, domain, tmp_path):
    rows = write_benchmark(tmp_path / "b", domain, per_split={"train": 3})["train"]
    images_at_begin: list[int] = []

    def on_begin(connection) -> None:  # type: ignore[no-untyped-def]
        if not connection.get_execution_options().get("aogplan_readonly"):
            images_at_begin.append(len(list(settings.images_dir.glob("*.png"))))

    event.listen(database.engine, "begin", on_begin)
    try:
        report = import_jsonl(
            database, settings, [json.dumps(r) for r in rows], base_dir=tmp_path / "b"
        )
    finally:
        event.remove(database.engine, "begin", on_begin)
    assert report.created == 3 and not report.rejected
    # The import's one write transaction for this chunk began with its 3 images already stored.
    assert images_at_begin and images_at_begin[-1] == 3
    assert images_at_begin[0] == 3


def test_an_api_import_follows_the_apis_rules_for_names_and_versions(tmp_path) -> None:
    """Annotations are filed under whoever imports them; a re-import that changes a stored
    annotation needs the version its export gave, like PUT /api/annotations."""
    settings = make_settings(tmp_path / "svc")
    prepare_database(settings)
    add_user(settings, "ann", "annotator")
    domain = load_household()
    aog = domain.task("pour_water").aog
    first, other = aog.parses()[0], aog.parses()[1]
    row = {
        "id": "kitchen-1",
        "split": "train",
        "task": "pour_water",
        "scene": CUP_AND_POT,
        "choices": first,
        "annotator": "somebody else",
    }

    def send(client, rows):  # type: ignore[no-untyped-def]
        body = "\n".join(json.dumps(r) for r in rows).encode()
        files = {"file": ("rows.jsonl", body, "application/x-ndjson")}
        response = client.post("/api/import/jsonl", files=files)
        assert response.status_code == 200, response.text
        return response.json()

    with TestClient(create_app(settings)) as client:
        sign_in(client, "ann")
        assert send(client, [row])["annotations"] == 1
        [stored] = client.get("/api/annotations").json()["data"]
        assert stored["annotator"] == "ann"  # not the name the file gave

        changed = send(client, [{**row, "choices": other}])
        assert changed["annotations"] == 0
        [rejected] = changed["rejected"]
        assert rejected["reason"].startswith("annotation_version:")
        assert f"version {stored['version']}" in rejected["reason"]

        exported = [json.loads(line) for line in client.get("/api/export.jsonl").text.splitlines()]
        assert exported[0]["annotation_version"] == stored["version"]
        edited = {**exported[0], "choices": other, "plan": None, "feasible": None}
        again = send(client, [edited])
        assert again["annotations"] == 1 and not again["rejected"], again["rejected"]
        [now] = client.get("/api/annotations").json()["data"]
        assert now["choices"] == other and now["version"] == stored["version"] + 1
