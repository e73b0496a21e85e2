"""A task added with no annotation and no pool scene of its own is learnt from its AOG alone:
every pool scene holding the objects all its plans need becomes a pool item for it."""

from __future__ import annotations

from app.jobs.data import pool_pairs, required_objects
from app.storage.domain import current_domain
from app.storage.scenes import create_scene
from app.storage.task_changes import create_task

NEW_TASK = "Task(A[ GetCup, Reach(bowl), pour_into(bowl), place_back(cup) ])"


def _box(cls: str, x: float) -> dict:
    return {"class": cls, "bbox": [x, 0.5, 0.05, 0.05]}


def test_a_new_task_gets_the_pool_scenes_that_hold_its_objects(database, domain):
    with database.transaction() as session:
        d = current_domain(session)
        with_both = create_scene(
            session, d, objects=[_box("cup", 0.1), _box("bowl", 0.3)], task="pour_water"
        )
        cup_only = create_scene(session, d, objects=[_box("cup", 0.1)], task="pour_water")
        create_task(session, name="fill_bowl", title="fill the bowl", seen=False, text=NEW_TASK)
    with database.transaction(readonly=True) as session:
        d = current_domain(session)
        assert required_objects(d.task("fill_bowl").aog, d.vocabulary) == {"cup", "bowl"}
        # make_tea's plans all need the cup and the tea box (the water source is a choice).
        assert required_objects(d.task("make_tea").aog, d.vocabulary) == {"cup", "tea_box"}
        pairs = {(p.scene_id, p.item.task) for p in pool_pairs(session, d)}
    assert (with_both.id, "fill_bowl") in pairs and (cup_only.id, "fill_bowl") not in pairs
    assert (with_both.id, "pour_water") in pairs and (cup_only.id, "pour_water") in pairs
    # Tasks that have pool scenes of their own keep only those.
    assert (with_both.id, "make_tea") not in pairs
