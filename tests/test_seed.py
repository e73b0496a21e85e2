"""`aogplan seed-demo`: the household domain and the benchmark splits, loaded once."""

from __future__ import annotations

import pytest
from factories import write_benchmark
from sqlalchemy import func, select

from app.cli import main
from app.config import get_settings
from app.db import Database
from app.models import Annotation, Scene, Task
from app.seed import seed_demo


def counts(settings) -> dict[str, int]:  # type: ignore[no-untyped-def]
    db = Database(settings.database_url)
    with db.transaction(readonly=True) as session:
        out = {
            split: session.scalar(
                select(func.count()).select_from(Scene).where(Scene.split == split)
            )
            for split in ("train", "val", "test", "test_unseen", "pool")
        }
        out["annotations"] = session.scalar(select(func.count()).select_from(Annotation))
        out["tasks"] = session.scalar(select(func.count()).select_from(Task))
        out["oracle"] = session.scalar(
            select(func.count()).select_from(Annotation).where(Annotation.source == "oracle")
        )
    db.dispose()
    return out


def test_seed_demo_loads_domain_splits_and_images_once(settings, domain, tmp_path):
    from ml.household import load_household

    write_benchmark(tmp_path / "bench", load_household())
    reports = seed_demo(settings, benchmark_dir=tmp_path / "bench", log=lambda _: None)
    assert reports["train"]["created"] == 4 and reports["train"]["rejected"] == []
    assert counts(settings) == {
        "train": 4, "val": 2, "test": 2, "test_unseen": 1, "pool": 3,
        "annotations": 9, "tasks": 15, "oracle": 9,
    }  # fmt: skip
    images = list(settings.images_dir.glob("*.png"))
    assert len(images) == 12  # every scene's image, stored under its content hash
    again = seed_demo(settings, benchmark_dir=tmp_path / "bench", log=lambda _: None)
    assert set(again.values()) == {"already loaded"}
    assert counts(settings)["annotations"] == 9


def test_seed_demo_builds_the_benchmark_when_it_is_missing(settings, monkeypatch):
    from ml.household import dataset, load_household

    calls = []

    def fake_build(seed, out_dir):  # type: ignore[no-untyped-def]
        calls.append((seed, out_dir))
        write_benchmark(out_dir, load_household(), per_split={"train": 2}, images=False)

    monkeypatch.setattr(dataset, "build_benchmark", fake_build)
    seed_demo(settings, log=lambda _: None)
    assert calls == [(0, settings.benchmark_dir)]
    assert counts(settings)["train"] == 2
    seed_demo(settings, log=lambda _: None)
    assert len(calls) == 1  # built once


def test_cli_seed_demo(settings, monkeypatch, tmp_path, capsys):
    from ml.household import load_household

    write_benchmark(tmp_path / "bench", load_household(), per_split={"val": 2}, images=False)
    monkeypatch.setenv("AOGPLAN_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("AOGPLAN_DATABASE_URL", settings.database_url)
    get_settings.cache_clear()
    try:
        assert main(["seed-demo", "--benchmark-dir", str(tmp_path / "bench")]) == 0
        assert "demo data ready" in capsys.readouterr().out
        assert counts(settings)["val"] == 2
        assert main(["seed-demo", "--benchmark-dir", str(tmp_path / "nowhere")]) == 1
        assert "none of train.jsonl" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


@pytest.fixture
def domain():  # type: ignore[no-untyped-def]
    """seed_demo installs the domain itself: the tests start from an empty database."""
    return None
