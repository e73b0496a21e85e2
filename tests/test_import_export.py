"""Import/export of scenes + annotations (JSONL, the benchmark's format) and COCO boxes."""

from __future__ import annotations

import io
import json

import pytest
from factories import write_benchmark
from PIL import Image
from sqlalchemy import func, select

from app.cli import main
from app.config import Settings, get_settings
from app.db import Database, upgrade
from app.models import Annotation, Scene
from app.storage.coco import import_coco
from app.storage.domain import install_domain
from app.storage.errors import InvalidInput
from app.storage.export import export_jsonl
from app.storage.transfer import import_jsonl, import_jsonl_file
from ml.household.dataset import read_split


def count(database: Database, model) -> int:  # type: ignore[no-untyped-def]
    with database.transaction(readonly=True) as session:
        return session.scalar(select(func.count()).select_from(model))


def test_import_then_export_round_trips_through_a_fresh_database(
    settings, database, domain, tmp_path
):
    written = write_benchmark(tmp_path / "bench", domain)
    for split in written:
        report = import_jsonl_file(database, settings, tmp_path / "bench" / f"{split}.jsonl")
        assert report.rejected == [], report.summary()
    assert count(database, Scene) == 12 and count(database, Annotation) == 9
    with database.transaction(readonly=True) as session:
        scene = session.scalars(select(Scene).where(Scene.external_id == "train-00001")).one()
        assert scene.image.startswith("images/") and (settings.data_dir / scene.image).is_file()
        assert (scene.width, scene.height) == (640, 480)

    out = tmp_path / "export" / "all.jsonl"
    out.parent.mkdir()
    with database.transaction(readonly=True) as session, out.open("w") as f:
        assert export_jsonl(session, f, settings=settings, images_to=out.parent) == 12
    exported = [json.loads(line) for line in out.read_text().splitlines()]
    originals = {r["id"]: r for rows in written.values() for r in rows}
    for row in exported:
        original = originals[row["id"]]
        for key in ("split", "task", "scene", "choices", "plan", "feasible", "source"):
            assert row[key] == original[key], (row["id"], key)
        assert (out.parent / row["image"]).is_file()
    # The method's own reader takes the export as it takes `aogplan data build`'s files.
    assert len(read_split(out)) == 12

    fresh_settings = settings.model_copy(update={"data_dir": tmp_path / "fresh"})
    fresh = Database(f"sqlite:///{tmp_path / 'fresh.db'}")
    upgrade(fresh)
    with fresh.transaction() as session:
        install_domain(session, domain)
    report = import_jsonl_file(fresh, fresh_settings, out)
    assert (report.created, report.annotations, report.rejected) == (12, 9, [])
    fresh.dispose()


def test_reimporting_is_idempotent_and_a_changed_row_updates_its_scene(
    settings, database, domain, tmp_path
):
    written = write_benchmark(tmp_path / "bench", domain, per_split={"train": 3}, images=False)
    path = tmp_path / "bench" / "train.jsonl"
    import_jsonl_file(database, settings, path)
    again = import_jsonl_file(database, settings, path)
    assert (again.created, again.updated, again.unchanged, again.annotations) == (0, 0, 3, 0)
    rows = written["train"]
    rows[0]["scene"]["agent"] = {"x": 0.01, "y": 0.01}
    rows[0]["choices"] = rows[0]["plan"] = rows[0]["feasible"] = None  # keep the annotation
    report = import_jsonl(database, settings, [json.dumps(r) for r in rows])
    assert (report.updated, report.unchanged) == (1, 2)
    with database.transaction(readonly=True) as session:
        scene = session.scalars(select(Scene).where(Scene.external_id == rows[0]["id"])).one()
        assert (scene.agent_x, scene.version) == (0.01, 2)


def test_bad_rows_are_rejected_with_line_and_reason_and_good_ones_imported(
    settings, database, domain, tmp_path
):
    (good,) = write_benchmark(tmp_path / "b", domain, per_split={"train": 1})["train"]
    (tmp_path / "secret.png").write_bytes(b"not for import")

    def variant(**changes):  # type: ignore[no-untyped-def]
        return json.dumps({**good, "id": f"x{len(changes)}{sorted(changes)}", **changes})

    cup = {"class": "cup", "bbox": [0.1, 0.1, 0.1, 0.1]}
    lines = [
        json.dumps(good),  # 1: fine
        "{not json",  # 2
        variant(scene={"objects": [{"class": "dog", "bbox": [0, 0, 0.1, 0.1]}]}),  # 3
        variant(task="make_coffee"),  # 4
        variant(choices=[9]),  # 5
        variant(plan=["hold(cup)"]),  # 6
        variant(image="../secret.png"),  # 7
        variant(image="images/missing.png"),  # 8
        variant(task=None),  # 9: a labeled row without its task
        variant(split="holdout"),  # 10
        "",  # blank lines are skipped, not rejected
        variant(scene={"objects": [cup, cup]}, choices=None, plan=None, feasible=None),  # 12
        json.dumps([1, 2]),  # 13
    ]
    (tmp_path / "b" / "mixed.jsonl").write_text("\n".join(lines) + "\n")
    report = import_jsonl_file(database, settings, tmp_path / "b" / "mixed.jsonl")
    reasons = {r.row: r.reason for r in report.rejected}
    assert report.created == 1 and report.annotations == 1
    assert sorted(reasons) == [2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 13]
    assert "not valid JSON" in reasons[2]
    assert "scene.objects[0].class: unknown class 'dog'; allowed: cup" in reasons[3]
    assert "unknown task 'make_coffee'; allowed:" in reasons[4]
    assert reasons[5].startswith("choices:") and "allowed: 0..1" in reasons[5]
    assert reasons[6].startswith("plan:")
    assert "must be a path inside the import folder" in reasons[7]
    assert "not found next to the imported file" in reasons[8]
    assert "needs its task" in reasons[9]
    assert "unknown split 'holdout'" in reasons[10]
    assert "a second 'cup'" in reasons[12]
    assert "a row is a JSON object" in reasons[13]
    assert "row 3: scene.objects[0].class" in report.summary()
    assert count(database, Scene) == 1  # nothing half-imported from a rejected row


def _png(path, size=(200, 100)) -> None:  # type: ignore[no-untyped-def]
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.new("RGB", size, (200, 180, 150)).save(path)


def test_coco_boxes_become_scenes_and_bad_elements_are_reported(
    settings, database, domain, tmp_path
):
    _png(tmp_path / "imgs" / "kitchen.png")
    _png(tmp_path / "imgs" / "lab.png")
    coco = {
        "images": [
            {"id": 1, "file_name": "kitchen.png", "width": 200, "height": 100},
            {"id": 2, "file_name": "lab.png", "width": 200, "height": 100},
            {"id": 3, "file_name": "sizeless.png"},
            {"id": 4, "file_name": "../../etc/passwd", "width": 10, "height": 10},
        ],
        "categories": [{"id": 1, "name": "cup"}, {"id": 2, "name": "dog"},
                       {"id": 3, "name": "pot"}],
        "annotations": [
            {"image_id": 1, "category_id": 1, "bbox": [20, 50, 16, 12],
             "attributes": {"content": "water"}},
            {"image_id": 1, "category_id": 3, "bbox": [170, 40, 30.5, 20]},  # 0.5 px too wide
            {"image_id": 1, "category_id": 2, "bbox": [0, 0, 10, 10]},  # dog
            {"image_id": 1, "category_id": 1, "bbox": [60, 10, 10, 10]},  # a second cup
            {"image_id": 2, "category_id": 1, "bbox": [190, 10, 30, 10]},  # outside
            {"image_id": 2, "category_id": 3, "bbox": [10, 10, 30, 10],
             "attributes": {"temperature": "warm"}},
            {"image_id": 9, "category_id": 1, "bbox": [0, 0, 1, 1]},
        ],
    }  # fmt: skip
    report = import_coco(database, settings, coco, images_dir=tmp_path / "imgs")
    reasons = {r.row: r.reason for r in report.rejected}
    assert report.created == 2
    assert "category 'dog' is not a scene class" in reasons["annotations[2]"]
    assert "a second 'cup' in 'kitchen.png'" in reasons["annotations[3]"]
    assert "lies outside its 200 x 100 image" in reasons["annotations[4]"]
    assert "unknown value 'warm' for pot.temperature" in reasons["annotations[5]"]
    assert "image_id 9 is not among the images" in reasons["annotations[6]"]
    assert "needs its width and height" in reasons["images[2]"]
    assert "must be a path inside the import folder" in reasons["images[3]"]
    with database.transaction(readonly=True) as session:
        kitchen = session.scalars(select(Scene).where(Scene.name == "kitchen.png")).one()
        boxes = {o.class_name: [o.x, o.y, o.w, o.h] for o in kitchen.objects}
        assert boxes["cup"] == pytest.approx([0.1, 0.5, 0.08, 0.12])
        assert boxes["pot"] == pytest.approx([0.85, 0.4, 0.15, 0.2])  # clipped to the edge
        assert kitchen.objects[0].attributes == {"content": "water"}
        assert (kitchen.split, kitchen.source, kitchen.width) == ("pool", "coco", 200)
        assert (settings.data_dir / kitchen.image).is_file()
    again = import_coco(database, settings, coco, images_dir=tmp_path / "imgs")
    assert (again.created, again.unchanged) == (0, 2)


def test_a_file_that_is_not_coco_is_one_clear_error(settings, database, domain):
    with pytest.raises(InvalidInput, match="images: missing or not a list"):
        import_coco(database, settings, {"annotations": []})


@pytest.fixture
def cli_env(settings: Settings, database, domain, monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setenv("AOGPLAN_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("AOGPLAN_DATABASE_URL", settings.database_url)
    get_settings.cache_clear()
    yield settings
    get_settings.cache_clear()


def test_cli_import_reports_rejected_rows_and_export_writes_jsonl(
    cli_env, domain, tmp_path, capsys
):
    (good,) = write_benchmark(tmp_path / "b", domain, per_split={"train": 1}, images=False)["train"]
    bad = {**good, "id": "bad", "task": "nope"}
    path = tmp_path / "in.jsonl"
    path.write_text(json.dumps(good) + "\n" + json.dumps(bad) + "\n")
    assert main(["import", "scenes", str(path)]) == 1  # a rejected row: exit status 1
    printed = capsys.readouterr().out
    assert "1 scenes created" in printed and "row 2: task: unknown task 'nope'" in printed
    assert main(["export", str(tmp_path / "out.jsonl")]) == 0
    rows = [json.loads(line) for line in (tmp_path / "out.jsonl").read_text().splitlines()]
    assert [r["id"] for r in rows] == [good["id"]]
    assert main(["import", "scenes", str(tmp_path / "absent.jsonl")]) == 1
    assert "no such file" in capsys.readouterr().err


def test_export_to_a_stream_filters_by_split(settings, database, domain, tmp_path):
    write_benchmark(tmp_path / "b", domain, per_split={"train": 2, "pool": 2}, images=False)
    for split in ("train", "pool"):
        import_jsonl_file(database, settings, tmp_path / "b" / f"{split}.jsonl")
    out = io.StringIO()
    with database.transaction(readonly=True) as session:
        assert export_jsonl(session, out, splits=["pool"]) == 2
    rows = [json.loads(line) for line in out.getvalue().splitlines()]
    assert {r["split"] for r in rows} == {"pool"}
    assert all(r["choices"] is None for r in rows)
