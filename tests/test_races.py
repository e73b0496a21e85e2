"""Two transactions at once, on both backends: the second waits for the first's row locks
instead of deciding on what it read before the first committed (PostgreSQL reads committed
rows without waiting; SQLite serializes writers anyway)."""

from __future__ import annotations

import datetime as dt
import threading
from collections.abc import Callable
from typing import Any

from api_helpers import CUP_AND_POT
from sqlalchemy import event, select

from app.errors import ApiError
from app.jobs import queue
from app.models import Annotation, GeneratedSample, Job
from app.routes.accounts import UserUpdate, update_user
from app.security import accounts
from app.storage.annotations import save_annotation
from app.storage.domain import current_version, get_task
from app.storage.samples import replace_pending
from app.storage.samples import review_sample as review
from app.storage.scenes import create_scene
from ml.household import load_household

PASSWORD = "a long enough password"
AOG = load_household().task("pour_water").aog


def while_held(database, first: Callable[[Any], Any], second: Callable[[Any], Any]) -> Any:  # type: ignore[no-untyped-def]
    """Run `first` in a transaction left open, then `second` in another thread's transaction;
    commit the first once the second has had time to read; return what the second gave."""
    outcome: dict[str, Any] = {}

    def run_second() -> None:
        try:
            with database.transaction() as session:
                outcome["value"] = second(session)
        except Exception as exc:  # noqa: BLE001 - the test looks at what it raised
            outcome["error"] = exc

    with database.transaction() as session:
        first(session)
        session.flush()
        thread = threading.Thread(target=run_second)
        thread.start()
        thread.join(timeout=3)  # unlocked, the second is done by now; locked, it waits
    thread.join(timeout=60)
    assert not thread.is_alive()
    return outcome


def test_two_admins_demoting_each_other_leave_one_admin(database) -> None:
    with database.transaction() as session:
        for name in ("ada", "bob"):
            accounts.create_user(session, name, PASSWORD, "admin")

    outcome = while_held(
        database,
        lambda s: update_user("ada", UserUpdate(role="annotator"), s),
        lambda s: update_user("bob", UserUpdate(role="annotator"), s),
    )
    assert isinstance(outcome.get("error"), ApiError) and outcome["error"].status == 409
    with database.transaction(readonly=True) as session:
        assert accounts.count_admins(session) == 1


def test_a_cancel_does_not_overwrite_a_job_just_claimed(database) -> None:
    with database.transaction() as session:
        job = queue.enqueue(session, "evaluate", {})
    outcome: dict[str, Any] = {}

    def cancel() -> None:
        with database.transaction() as session:
            outcome["state"] = queue.cancel(session, job.id).state

    canceller = threading.Thread(target=cancel)

    def just_before_the_claim_commits(connection) -> None:  # type: ignore[no-untyped-def]
        if "started" not in outcome:
            outcome["started"] = True
            canceller.start()
            canceller.join(timeout=3)  # unlocked, the cancel has read "queued" by now

    event.listen(database.engine, "commit", just_before_the_claim_commits)
    try:
        claimed = queue.claim(database, "worker-1", lease_seconds=60)
    finally:
        event.remove(database.engine, "commit", just_before_the_claim_commits)
    canceller.join(timeout=60)
    assert claimed is not None and claimed.job_id == job.id
    assert outcome.get("state") == "running", outcome
    with database.transaction(readonly=True) as session:
        stored = session.get(Job, job.id)
        assert stored.state == "running" and stored.cancel_requested  # the worker will stop


def test_parallel_guesses_get_no_more_tries_than_one_after_another(database) -> None:
    with database.transaction() as session:
        accounts.create_user(session, "cy", PASSWORD, "annotator")
    now = dt.datetime.now(dt.UTC)
    for _ in range(accounts.FREE_FAILURES - 1):
        with database.transaction() as session:
            try:
                accounts.authenticate(session, "cy", "guess", "10.0.0.9", now=now)
            except accounts.LoginRefused:
                pass

    def guess(session):  # type: ignore[no-untyped-def]
        try:
            accounts.authenticate(session, "cy", "guess", "10.0.0.9", now=now)
        except accounts.LoginRefused as refused:
            return refused.status
        return 200

    statuses = []

    def first(session):  # type: ignore[no-untyped-def]
        statuses.append(guess(session))

    outcome = while_held(database, first, guess)
    # The free tries were used up by the first: the second, at the same moment, is throttled.
    assert statuses == [401] and outcome.get("value") == 429, (statuses, outcome)


def _one_pending_sample(database, domain) -> int:  # type: ignore[no-untyped-def]
    with database.transaction() as session:
        scene = create_scene(session, domain, objects=CUP_AND_POT["objects"])
        task = get_task(session, "pour_water")
        replace_pending(session, [_row(session, scene.id, task)], job_id=None, model_version=None)
    with database.transaction(readonly=True) as session:
        return session.scalars(select(GeneratedSample.id)).one()


def _row(session, scene_id: int, task) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    choices = AOG.parses()[0]
    return {
        "scene_id": scene_id,
        "task_id": task.id,
        "task_version_id": current_version(session, task).id,
        "choices": choices,
        "distributions": [[0.6, 0.4]] * len(choices),
        "plan": [],
        "feasible": True,
        "uncertainty": 0.5,
    }


def test_replacing_pending_samples_keeps_a_verdict_given_meanwhile(database, domain) -> None:
    sample_id = _one_pending_sample(database, domain)
    with database.transaction(readonly=True) as session:
        sample = session.get(GeneratedSample, sample_id)
        scene_id, task = sample.scene_id, get_task(session, "pour_water")

    def replace(session):  # type: ignore[no-untyped-def]
        replace_pending(session, [_row(session, scene_id, task)], job_id=None, model_version=None)

    # The reviewer's verdict commits while a generation job is about to replace the sample.
    outcome = while_held(
        database, lambda s: review(s, sample_id, "accept", reviewer="rev"), replace
    )
    assert "error" not in outcome, outcome
    with database.transaction(readonly=True) as session:
        states = sorted(s.review_state for s in session.scalars(select(GeneratedSample)))
    assert states == ["accepted", "pending"]  # the verdict stayed; a new pending one joined


def test_re_reviewing_a_correction_keeps_an_annotation_edited_since(database, domain) -> None:
    sample_id = _one_pending_sample(database, domain)
    with database.transaction() as session:
        corrected = review(session, sample_id, "correct", reviewer="rev", choices=AOG.parses()[2])
        annotation_id, version = corrected.annotation_id, corrected.version
    with database.transaction() as session:
        annotation = session.get(Annotation, annotation_id)
        save_annotation(
            session,
            scene_id=annotation.scene_id,
            task="pour_water",
            choices=AOG.parses()[3],
            annotator="ann",
            source=annotation.source,  # what PUT /api/annotations/{id} keeps
            expected_version=annotation.version,
        )
    with database.transaction() as session:
        review(session, sample_id, "reject", reviewer="rev", expected_version=version)
    with database.transaction(readonly=True) as session:
        kept = session.get(Annotation, annotation_id)
        assert kept is not None and kept.choices == AOG.parses()[3]
