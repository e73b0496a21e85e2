"""Storage: scenes with optimistic versions, annotations validated on their AOG version,
generated samples and their review - on SQLite and PostgreSQL."""

from __future__ import annotations

import copy

import pytest
from factories import make_annotated, make_scene, oracle_scene

from app.jobs.data import pool_pairs, training_data
from app.models import Annotation, GeneratedSample
from app.storage import annotations as annotations_store
from app.storage import domain as domain_store
from app.storage import samples as samples_store
from app.storage import scenes as scenes_store
from app.storage.errors import Conflict, InvalidInput, NotFound
from ml.domain.errors import ChoiceError, PlanError, SceneError

CUP = {"class": "cup", "bbox": [0.1, 0.5, 0.08, 0.12], "attributes": {"content": "water"}}
POT = {"class": "pot", "bbox": [0.6, 0.4, 0.15, 0.2]}


# Scenes ----------------------------------------------------------------------------------


def test_create_scene_validates_and_normalizes(database, domain):
    with database.transaction() as session:
        scene = scenes_store.create_scene(session, domain, objects=[CUP, POT], name="kitchen")
        public = scenes_store.scene_public(scene)
    assert public["version"] == 1 and public["split"] == "pool"
    assert public["objects"][1] == {
        "class": "pot",
        "bbox": [0.6, 0.4, 0.15, 0.2],
        "attributes": {"content": "empty", "temperature": "cold"},  # defaults filled in
    }
    assert public["agent"] == {"x": 0.5, "y": 1.0}


@pytest.mark.parametrize(
    ("objects", "message"),
    [
        ([{"class": "dog", "bbox": [0, 0, 0.1, 0.1]}], "unknown class 'dog'; allowed: cup"),
        ([CUP, CUP], "a second 'cup'"),
        ([{**CUP, "bbox": [0.95, 0.5, 0.1, 0.1]}], "lies outside the image"),
        ([{**CUP, "attributes": {"content": "tea"}}], "unknown value 'tea' for cup.content"),
    ],
)
def test_create_scene_refuses_what_the_domain_refuses(database, domain, objects, message):
    with database.transaction() as session, pytest.raises(SceneError, match=message):
        scenes_store.create_scene(session, domain, objects=objects)


def test_unknown_split_and_task_name_the_allowed_values(database, domain):
    with database.transaction() as session:
        with pytest.raises(InvalidInput, match="unknown split 'training'; allowed: train, val"):
            scenes_store.create_scene(session, domain, objects=[CUP], split="training")
        with pytest.raises(InvalidInput, match="unknown task 'tea'; allowed: pour_cup_into_bowl"):
            scenes_store.create_scene(session, domain, objects=[CUP], task="tea")


def test_a_stale_scene_update_is_a_conflict_carrying_the_current_scene(database, domain):
    """Two people edit one scene: the second save, based on version 1, is refused."""
    with database.transaction() as session:
        scene_id = scenes_store.create_scene(session, domain, objects=[CUP]).id
    with database.transaction() as session:  # the first editor moves the cup
        moved = {**CUP, "bbox": [0.2, 0.5, 0.08, 0.12]}
        scenes_store.update_scene(session, domain, scene_id, expected_version=1, objects=[moved])
    with database.transaction() as session, pytest.raises(Conflict) as caught:
        scenes_store.update_scene(session, domain, scene_id, expected_version=1, objects=[CUP, POT])
    assert "is at version 2" in str(caught.value)
    current = caught.value.current["scene"]
    assert current["version"] == 2 and current["objects"][0]["bbox"][0] == 0.2
    with database.transaction(readonly=True) as session:
        stored = scenes_store.get_scene(session, scene_id)
        assert [o.class_name for o in stored.objects] == ["cup"]  # nothing overwritten


def test_list_scenes_filters_and_pages(database, domain):
    with database.transaction() as session:
        for i in range(5):
            make_scene(session, domain, seed=i, split="pool" if i % 2 else "train")
        make_annotated(session, domain, seed=10, split="train")
    with database.transaction(readonly=True) as session:
        page, total = scenes_store.list_scenes(session, split="train", limit=2)
        assert (len(page), total) == (2, 4)
        _, annotated = scenes_store.list_scenes(session, annotated=True)
        assert annotated == 1
        newest, _ = scenes_store.list_scenes(session, sort="-id", limit=1)
        assert newest[0].id == 6
        with pytest.raises(InvalidInput, match="unknown sort 'size'"):
            scenes_store.list_scenes(session, sort="size")
        with pytest.raises(NotFound, match="no scene 999"):
            scenes_store.get_scene(session, 999)


# Annotations -----------------------------------------------------------------------------


def test_annotation_choices_are_validated_and_yield_their_plan(database, domain):
    scene_ml, label = oracle_scene(domain, "pour_water", 7)
    with database.transaction() as session:
        scene = make_scene(session, domain, task="pour_water", seed=7)
        saved = annotations_store.save_annotation(
            session, scene_id=scene.id, task="pour_water", choices=list(label.choices)
        )
        public = annotations_store.annotation_public(saved)
    assert public["plan"] == [str(a) for a in label.plan]
    assert public["feasible"] is True and public["task_version"] == 1 and public["version"] == 1
    with database.transaction() as session:
        with pytest.raises(ChoiceError, match="allowed: 0..1"):
            annotations_store.save_annotation(
                session, scene_id=scene.id, task="pour_water", choices=[7], expected_version=1
            )
        with pytest.raises(ChoiceError, match="incomplete"):
            annotations_store.save_annotation(
                session, scene_id=scene.id, task="pour_water", choices=[0], expected_version=1
            )
        with pytest.raises(PlanError, match="step 1 'grasp\\(pot\\)' is not allowed"):
            annotations_store.save_annotation(
                session, scene_id=scene.id, task="pour_water", plan=["grasp(pot)"]
            )


def test_an_annotation_can_be_given_as_a_plan(database, domain):
    _, label = oracle_scene(domain, "clean_board", 3)
    with database.transaction() as session:
        scene = make_scene(session, domain, task="clean_board", seed=3)
        saved = annotations_store.save_annotation(
            session, scene_id=scene.id, task="clean_board", plan=[str(a) for a in label.plan]
        )
        assert tuple(saved.choices) == label.choices


def test_a_stale_annotation_save_is_a_conflict(database, domain):
    _, label = oracle_scene(domain, "pour_water", 7)
    with database.transaction() as session:
        scene, first = make_annotated(session, domain, seed=7, annotator="ann")
    with database.transaction() as session, pytest.raises(Conflict) as caught:
        # A second person, whose page was loaded before the annotation existed.
        annotations_store.save_annotation(
            session, scene_id=scene.id, task="pour_water", choices=list(label.choices)
        )
    assert "is at version 1 (by ann" in str(caught.value)
    assert caught.value.current["annotation"]["id"] == first.id
    with database.transaction() as session:
        updated = annotations_store.save_annotation(
            session,
            scene_id=scene.id,
            task="pour_water",
            choices=list(label.choices),
            comment="checked",
            expected_version=1,
        )
        assert updated.version == 2


def test_an_edited_aog_is_a_new_version_and_old_annotations_keep_theirs(database, domain):
    with database.transaction() as session:
        scene, old = make_annotated(session, domain, task="clean_board", seed=3)
        old_plan = list(old.plan)
        aog = copy.deepcopy(domain.task("clean_board").aog.to_dict())
        # Edit: the last step (place_back(eraser)) becomes put away in the closet. Same choices,
        # another plan: the old annotation must not silently change its meaning.
        leaf = next(n for n in reversed(aog["nodes"]) if n.get("action") == "place_back")
        leaf["action"], leaf["object"] = "put_into", "closet"
        new_version = domain_store.add_task_version(session, "clean_board", aog, note="test edit")
    assert new_version.version == 2
    with database.transaction(readonly=True) as session:
        kept = session.get(Annotation, old.id)
        assert kept.task_version.version == 1
        assert list(kept.plan) == old_plan  # read with the AOG it was made on
        edited = domain_store.current_domain(session)
        assert edited.hash() != domain.hash()
        # Training leaves it out (the new AOG cannot yield its plan) and says so.
        data = training_data(session, edited)
        assert all(s.sample_id != f"annotation:{old.id}" for s in data.annotated)
        assert "older AOG version" in data.notes[0]
    with database.transaction() as session:
        _, label = oracle_scene(domain, "clean_board", 4)
        other = make_scene(session, domain, task="clean_board", seed=4)
        fresh = annotations_store.save_annotation(
            session, scene_id=other.id, task="clean_board", choices=list(label.choices)
        )
        assert fresh.task_version.version == 2
        assert fresh.plan[-1] == "put_into(closet)"


def test_installing_the_domain_twice_changes_nothing(database, domain):
    with database.transaction() as session:
        before = domain_store.domain_row(session).domain_hash
        domain_store.install_domain(session, domain)
        assert domain_store.domain_row(session).domain_hash == before == domain.hash()
        assert all(t.current_version == 1 for t in domain_store.list_tasks(session))


# Generated samples and review ------------------------------------------------------------


def _samples(database, domain, n: int = 3) -> list[int]:  # type: ignore[no-untyped-def]
    """Pending samples on pool scenes, uncertainty 0.1 .. 0.1 * n."""
    ids = []
    with database.transaction() as session:
        for i in range(n):
            _, label = oracle_scene(domain, "pour_water", 50 + i)
            scene = make_scene(session, domain, seed=50 + i, split="pool")
            task = domain_store.get_task(session, "pour_water")
            rows = [
                dict(
                    scene_id=scene.id,
                    task_id=task.id,
                    task_version_id=domain_store.current_version(session, task).id,
                    choices=list(label.choices),
                    distributions=[[0.5, 0.5]] * len(label.choices),
                    plan=[str(a) for a in label.plan],
                    feasible=True,
                    uncertainty=0.1 * (i + 1),
                )
            ]
            samples_store.replace_pending(session, rows, job_id=None, model_version=None)
            ids.append(
                session.query(GeneratedSample.id).order_by(GeneratedSample.id.desc()).first()[0]
            )
    return ids


def test_samples_are_listed_most_uncertain_first(database, domain):
    ids = _samples(database, domain)
    with database.transaction(readonly=True) as session:
        page, total = samples_store.list_samples(session, review_state="pending")
        assert total == 3
        assert [s.id for s in page] == list(reversed(ids))
        with pytest.raises(InvalidInput, match="unknown review state 'done'"):
            samples_store.list_samples(session, review_state="done")


def test_review_accept_correct_reject_and_what_training_sees(database, domain):
    accepted, corrected, rejected = _samples(database, domain)
    _, label = oracle_scene(domain, "pour_water", 60)
    with database.transaction() as session:
        samples_store.review_sample(session, accepted, "accept", reviewer="rev")
        fixed = samples_store.review_sample(
            session, corrected, "correct", reviewer="rev", choices=list(label.choices)
        )
        samples_store.review_sample(session, rejected, "reject", reviewer="rev")
        annotation = session.get(Annotation, fixed.annotation_id)
        assert (annotation.source, annotation.annotator) == ("review", "rev")
        assert tuple(annotation.choices) == label.choices
    with database.transaction(readonly=True) as session:
        data = training_data(session, domain)
        ids = {s.sample_id for s in data.annotated}
        assert f"sample:{accepted}" in ids  # accepted: counts as an annotation
        assert f"annotation:{fixed.annotation_id}" in ids  # corrected: its annotation
        assert f"sample:{rejected}" not in ids | {s.sample_id for s in data.generated_plans}
        # The corrected and reviewed pairs are not labeled again by generation.
        assert pool_pairs(session, domain, ["pour_water"]) == []


def test_a_second_review_needs_the_version_it_was_read_at(database, domain):
    (sample_id,) = _samples(database, domain, 1)
    with database.transaction() as session:
        samples_store.review_sample(session, sample_id, "accept", reviewer="a")
    with database.transaction() as session, pytest.raises(Conflict, match="already reviewed"):
        samples_store.review_sample(session, sample_id, "reject", reviewer="b")
    with database.transaction() as session:
        again = samples_store.review_sample(
            session, sample_id, "reject", reviewer="b", expected_version=2
        )
        assert (again.review_state, again.reviewer) == ("rejected", "b")
    with database.transaction() as session:
        with pytest.raises(InvalidInput, match="a correction needs the right or-node choices"):
            samples_store.review_sample(session, sample_id, "correct", expected_version=3)
        with pytest.raises(InvalidInput, match="unknown review action 'approve'"):
            samples_store.review_sample(session, sample_id, "approve", expected_version=3)


def test_regeneration_replaces_pending_samples_and_keeps_reviewed_ones(database, domain):
    first, second = _samples(database, domain, 2)
    with database.transaction() as session:
        samples_store.review_sample(session, first, "accept")
        kept = session.get(GeneratedSample, first)
        stale = session.get(GeneratedSample, second)
        rows = [
            dict(
                scene_id=s.scene_id,
                task_id=s.task_id,
                task_version_id=s.task_version_id,
                choices=list(s.choices),
                distributions=s.distributions,
                plan=list(s.plan),
                feasible=True,
                uncertainty=0.9,
            )
            for s in (stale,)
        ]
        samples_store.replace_pending(session, rows, job_id=None, model_version=None)
    with database.transaction(readonly=True) as session:
        states = sorted(
            (s.review_state, s.uncertainty) for s in session.query(GeneratedSample).all()
        )
        assert states == [("accepted", pytest.approx(0.1)), ("pending", 0.9)]
        assert session.get(GeneratedSample, kept.id) is not None
