"""The planner facade of POST /plan, and a fixed-seed end-to-end run that learns."""

from __future__ import annotations

import math

import pytest
from action_helpers import domain, splits, tiny_config

from ml.domain.aog import TASK_FAIL_ACTION
from ml.metrics import evaluate
from ml.models.config import AOGLSTMConfig
from ml.planner import Planner
from ml.samples import AnnotatedSample
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm


@pytest.fixture(scope="module")
def ours():  # type: ignore[no-untyped-def]
    data = splits()
    return train_action_lstm(
        domain(), data["train"][:60], [], data["val"][:10], tiny_config(epochs=2), seed=0
    ).model


def _items(n: int = 16) -> list:
    return [(s.task, s.scene) for s in splits()["val"][:n]]


def test_one_result_per_item_in_order_and_valid_by_construction(ours) -> None:  # type: ignore[no-untyped-def]
    items = _items() + [(s.task, s.scene) for s in splits()["test_unseen"][:6]]
    results = Planner(domain(), action_model=ours).plan_batch(items)
    assert [r.task for r in results] == [t for t, _ in items]
    assert all(r.valid_parse for r in results)
    for r in results:
        assert all(0.0 < p <= 1.0 for _, p in r.steps)
        assert r.feasible == (r.plan != [TASK_FAIL_ACTION])


def test_batching_does_not_change_answers(ours) -> None:  # type: ignore[no-untyped-def]
    """The micro-batcher may put any requests together: each answer must stay the same."""
    planner = Planner(domain(), action_model=ours)
    items = _items(12)
    together = planner.plan_batch(items)
    alone = [planner.plan_batch([item])[0] for item in items]
    for a, b in zip(together, alone, strict=True):
        assert a.plan == b.plan
        assert [p for _, p in a.steps] == pytest.approx([p for _, p in b.steps], abs=1e-5)


def test_infeasible_is_task_fail_and_not_feasible() -> None:
    data = splits()
    infeasible = [s for s in data["train"] if s.plan == (TASK_FAIL_ACTION,)][:3]
    assert infeasible
    nn = train_action_lstm(domain(), data["train"], kind="nn").model  # answers itself
    results = Planner(domain(), action_model=nn).plan_batch([(s.task, s.scene) for s in infeasible])
    for r in results:
        assert r.plan == [TASK_FAIL_ACTION] and not r.feasible and r.valid_parse


def test_aog_decoder_uses_the_parse_and_multiplies_branch_probabilities() -> None:
    d = domain()
    data = splits()
    annotated = [
        AnnotatedSample(s.task, s.scene, tuple(d.tasks[s.task].aog.choices_for_plan(s.plan)))
        for s in data["train"][:40]
    ]
    config = AOGLSTMConfig(epochs=1, hidden=16, feature_hidden=16)
    aog = train_aog_lstm(d, annotated, [], config, seed=0).model
    planner = Planner(d, aog_model=aog)
    items = _items(8)
    results = planner.plan_batch(items, decoder="aog")
    from ml.generate import predict_parses

    parses = predict_parses(aog, [t for t, _ in items], [s for _, s in items])
    for i, r in enumerate(results):
        assert r.valid_parse
        n = int(parses.lengths[i])
        chosen = parses.distributions[i, :n].max(dim=-1).values
        # every decision precedes some leaf in these graphs, so the products agree
        assert math.prod(p for _, p in r.steps) == pytest.approx(float(chosen.prod()), rel=1e-4)


def test_errors_name_the_problem(ours) -> None:  # type: ignore[no-untyped-def]
    planner = Planner(domain(), action_model=ours)
    scene = splits()["val"][0].scene
    with pytest.raises(ValueError, match="unknown task 'fly'"):
        planner.plan_batch([("fly", scene)])
    with pytest.raises(ValueError, match="unknown decoder 'beam'"):
        planner.plan_batch([("make_tea", scene)], decoder="beam")
    with pytest.raises(ValueError, match="needs an AOG-LSTM"):
        planner.plan_batch([("make_tea", scene)], decoder="aog")
    assert planner.plan_batch([]) == []


def test_fixed_seed_end_to_end_run_learns() -> None:
    """A small "ours" Action-LSTM on the 215 annotations plans far better than NN."""
    d = domain()
    data = splits()
    held_out = data["val"][120:]
    nn = train_action_lstm(d, data["train"], kind="nn").model
    nn_acc = evaluate(nn, d, held_out, with_success=False)["sequence_accuracy"]
    config = tiny_config(
        hidden=64,
        feature_hidden=32,
        object_hidden=32,
        scorer_hidden=32,
        epochs=20,
        eval_every=5,
        batch_size=32,
        select_decoder="constrained",
    )
    model = train_action_lstm(d, data["train"], [], data["val"][:120], config, seed=0).model
    metrics = evaluate(model, d, held_out)
    assert metrics["valid_parse_rate"] == 1.0
    assert metrics["sequence_accuracy"] > nn_acc + 0.3, (metrics["sequence_accuracy"], nn_acc)
    assert metrics["success_rate"] > nn_acc + 0.3


def test_scoring_only_allowed_candidates_changes_nothing(ours) -> None:  # type: ignore[no-untyped-def]
    """Constrained decoding lets the model score only the allowed atomic actions; the plans
    and their p must be those of scoring all of them."""
    items = _items(16) + [(s.task, s.scene) for s in splits()["test_unseen"][:8]]
    fast = Planner(domain(), action_model=ours).plan_batch(items)
    step = ours.step

    def full_step(state, a, o, graph=None):  # type: ignore[no-untyped-def]
        graph = {k: v for k, v in (graph or {}).items() if k != "restrict"} or None
        return step(state, a, o, graph)

    ours.step = full_step
    try:
        slow = Planner(domain(), action_model=ours).plan_batch(items)
    finally:
        del ours.step
    for a, b in zip(fast, slow, strict=True):
        assert a.plan == b.plan
        assert [p for _, p in a.steps] == pytest.approx([p for _, p in b.steps], abs=1e-5)


def test_aog_plans_one_request_at_a_time_as_in_one_batch_and_cache_no_scene() -> None:
    # The planner encodes scenes with its own encoder (a service never sees a scene twice)
    # and keeps each parse's walk across requests: the same plans and p, bit for bit, as a
    # batch through the model's own (caching) encoder.
    d = domain()
    annotated = [
        AnnotatedSample(s.task, s.scene, tuple(d.tasks[s.task].aog.choices_for_plan(s.plan)))
        for s in splits()["train"][:40]
    ]
    config = AOGLSTMConfig(epochs=1, hidden=16, feature_hidden=16)
    aog = train_aog_lstm(d, annotated, [], config, seed=0).model
    items = _items(12)
    planner = Planner(d, aog_model=aog)
    one_by_one = [planner.plan_batch([item], decoder="aog")[0] for item in items * 2]
    assert not any(scene in aog.codec.scenes._cache for _, scene in items)
    from ml.generate import generate_samples
    from ml.planner import _step_probs
    from ml.samples import PoolItem

    pool = [PoolItem(t, s, sample_id=str(i)) for i, (t, s) in enumerate(items)]
    by_id = {g.sample_id: g for g in generate_samples(aog, d, pool)}
    for i, result in enumerate(one_by_one):
        sample = by_id[str(i % len(items))]
        assert result.plan == list(sample.plan)
        parse = planner._parse(result.task, tuple(sample.choices))
        chosen_p = [d[c] for c, d in zip(sample.choices, sample.distributions, strict=True)]
        expected = _step_probs(parse, chosen_p)
        assert result.steps == expected
