"""A second domain, not the household: the garden one (benchmarks/domains/garden: other actions
and objects, a three-way or-node, two-parameter macros, a near radius of 0.15 instead of
0.25), installed, imported and trained through the jobs with default model settings (fewer
epochs, for CI), then scored on scenes it never saw. Nothing here names a household object.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from app.jobs import queue
from app.jobs.worker import Worker
from app.storage.domain_changes import install_checked
from app.storage.transfer import import_jsonl_file
from ml.domain.folder import check_domain_folder

pytestmark = pytest.mark.slow

GARDEN = Path(__file__).resolve().parents[1] / "benchmarks" / "domains" / "garden"


def _generator():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("garden_generate", GARDEN / "generate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def _run(settings, database, kind: str, params: dict) -> dict:  # type: ignore[no-untyped-def]
    with database.transaction() as session:
        job_id = queue.enqueue(session, kind, params).id
    Worker(settings, database=database).run_once()
    with database.transaction(readonly=True) as session:
        done = queue.get_job(session, job_id)
        assert done.state == "succeeded", done.error
        return done.result


def test_the_garden_domain_is_learnt_from_18_annotations_per_task(settings, database, tmp_path):
    checked = check_domain_folder(GARDEN)
    assert checked.ok, checked.problems
    with database.transaction() as session:
        install_checked(session, checked.domain, checked.sources)
    rows = _generator().build(
        seed=3, sizes={"train": 18, "val": 8, "pool": 0, "test": 12, "test_unseen": 12}
    )
    for split, split_rows in rows.items():
        path = tmp_path / f"{split}.jsonl"
        path.write_text("".join(json.dumps(r) + "\n" for r in split_rows))
        assert not import_jsonl_file(database, settings, path).rejected

    trained = _run(settings, database, "train_aog_lstm", {"seed": 0, "config": {"epochs": 60}})
    assert trained["model"]["kind"] == "aog_lstm"
    scores = {
        split: _run(
            settings, database, "evaluate", {"kind": "aog_lstm", "split": split, "decoder": "aog"}
        )["metrics"]
        for split in ("test", "test_unseen")
    }
    # Seen tasks (7 x 12 scenes) and the three tasks nobody annotated (3 x 12 scenes).
    assert scores["test"]["sequence_accuracy"] >= 0.9, scores["test"]
    assert scores["test_unseen"]["sequence_accuracy"] >= 0.85, scores["test_unseen"]
    assert scores["test"]["valid_parse_rate"] == 1.0
    assert scores["test"]["success_rate"] is None  # no simulator for this domain
