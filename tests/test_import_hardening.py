"""A JSONL import cannot stall the service: every list and string of a row has the API's bound,
and images are decoded before the import takes the write lock."""

from __future__ import annotations

import json

import pytest
from factories import write_benchmark
from sqlalchemy import event, func, select

from app.models import Scene
from app.storage.transfer import import_jsonl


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
