"""The service's Action-LSTM training distils its teacher, on a domain that is not the
household (the garden one): train_aog_lstm -> generate_samples -> train_action_lstm with
`config.distill`, through the jobs; the registered version names the teacher it learnt from,
trained on annotations alone it needs none; a weight outside [0, 1] is refused by name."""

from __future__ import annotations

import json

import pytest
from test_second_domain import GARDEN, _generator, _run

from app.jobs import queue
from app.jobs.worker import Worker
from app.models import ModelVersion
from app.storage.domain_changes import install_checked
from app.storage.transfer import import_jsonl_file
from ml.domain.folder import check_domain_folder

pytestmark = pytest.mark.slow

TINY_ACTION = dict(hidden=16, feature_hidden=16, batch_size=8, epochs=2, eval_every=1)


@pytest.fixture
def garden(settings, database, tmp_path):  # type: ignore[no-untyped-def]
    checked = check_domain_folder(GARDEN)
    assert checked.ok, checked.problems
    with database.transaction() as session:
        install_checked(session, checked.domain, checked.sources)
    rows = _generator().build(seed=5, sizes={"train": 4, "val": 2, "pool": 2, "test": 0})
    for split, split_rows in rows.items():
        if split_rows:
            path = tmp_path / f"{split}.jsonl"
            path.write_text("".join(json.dumps(r) + "\n" for r in split_rows))
            assert not import_jsonl_file(database, settings, path).rejected
    return database


def _logs(database, job_id: int) -> list[str]:  # type: ignore[no-untyped-def]
    with database.transaction(readonly=True) as session:
        return [line.message for line in queue.job_logs(session, job_id)]


def test_train_action_lstm_distils_the_aog_lstm_that_labelled_the_pool(settings, garden):
    aog = _run(settings, garden, "train_aog_lstm", {"config": {"epochs": 4, "hidden": 16}})
    generated = _run(settings, garden, "generate_samples", {"score": False})
    assert generated["samples"] > 0
    config = {**TINY_ACTION, "distill": 0.5, "curriculum": False}
    with garden.transaction() as session:
        job_id = queue.enqueue(session, "train_action_lstm", {"config": config}).id
    Worker(settings, database=garden).run_once()
    with garden.transaction(readonly=True) as session:
        done = queue.get_job(session, job_id)
    assert done.state == "succeeded", done.error
    trained = done.result
    assert trained["teacher"] == aog["model"]
    assert trained["generated"] == generated["samples"]
    with garden.transaction(readonly=True) as session:
        row = session.get(ModelVersion, trained["model"]["id"])
        assert row.config["training"]["distill"] == 0.5 and row.config["teacher"] == aog["model"]
    assert any("distilling aog_lstm v1" in m for m in _logs(garden, job_id))


def test_annotations_alone_need_no_teacher_and_a_bad_weight_is_refused(settings, garden):
    params = {"config": {**TINY_ACTION, "distill": 0.5}, "use_generated": False}
    assert _run(settings, garden, "train_action_lstm", params)["teacher"] is None
    with garden.transaction() as session:
        job_id = queue.enqueue(session, "train_action_lstm", {"config": {"distill": 2}}).id
    Worker(settings, database=garden).run_once()
    with garden.transaction(readonly=True) as session:
        failed = queue.get_job(session, job_id)
    assert failed.state == "failed" and "distill=2: must be <= 1" in failed.error
