"""Sample generation: entropy, ranking by uncertainty, batched greedy decoding that agrees with
teacher forcing, and every pool item (unseen tasks too) labelled with a valid parse."""

from __future__ import annotations

import math

import pytest
import torch
from aog_helpers import household_split, tiny_domain, tiny_scene

from ml import generate
from ml.encode.parses import encode_batch
from ml.generate import entropy, generate_samples, predict_choices, predict_parses
from ml.household import load_household
from ml.models import build_model
from ml.models.config import AOGLSTMConfig
from ml.samples import PoolItem
from ml.train.aog_lstm import train_aog_lstm

SMALL = dict(hidden=32, feature_hidden=32)


def test_entropy_of_a_uniform_two_way_choice_is_ln_2():
    probs = torch.tensor([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0], [1 / 3, 1 / 3, 1 / 3]])
    got = entropy(probs)
    assert math.isclose(float(got[0]), math.log(2), rel_tol=1e-6)
    assert float(got[1]) == 0.0  # a padded branch (p = 0) adds nothing, not NaN
    assert math.isclose(float(got[2]), math.log(3), rel_tol=1e-6)


@pytest.fixture(scope="module")
def trained():
    domain = load_household()
    config = AOGLSTMConfig(epochs=10, **SMALL)
    return domain, train_aog_lstm(domain, household_split(3, 0), (), config, seed=0).model


def _pool(n_seen: int = 2, n_unseen: int = 2) -> list[PoolItem]:
    samples = household_split(n_seen, 5) + household_split(n_unseen, 6, seen=False)
    return [PoolItem(s.task, s.scene, sample_id=f"p{i}") for i, s in enumerate(samples)]


def test_generation_labels_every_item_with_a_parse_ranked_by_uncertainty(trained):
    domain, model = trained
    pool = _pool()
    generated = generate_samples(model, domain, pool, batch_size=7)
    assert sorted(g.sample_id for g in generated) == sorted(p.sample_id for p in pool)
    assert {g.task for g in generated} >= {"make_tea_pot", "pour_water_dispenser"}  # unseen
    uncertainties = [g.uncertainty for g in generated]
    assert uncertainties == sorted(uncertainties, reverse=True)
    assert uncertainties[0] > uncertainties[-1]
    for g in generated:
        aog = domain.task(g.task).aog
        aog.validate_choices(list(g.choices))
        assert list(g.plan) == aog.plan(list(g.choices))
        widths = [aog.n_branches(n) for n in aog.walk(list(g.choices)).or_nodes]
        assert [len(d) for d in g.distributions] == widths
        for dist, choice in zip(g.distributions, g.choices, strict=True):
            assert math.isclose(sum(dist), 1.0, rel_tol=1e-5)
            assert max(range(len(dist)), key=dist.__getitem__) == choice  # greedy
        mean_entropy = sum(-sum(p * math.log(p) for p in d if p > 0) for d in g.distributions)
        assert math.isclose(g.uncertainty, mean_entropy / len(g.choices), rel_tol=1e-4)


def test_the_batch_size_does_not_change_the_samples(trained):
    domain, model = trained
    pool = _pool()
    one = generate_samples(model, domain, pool, batch_size=1)
    many = generate_samples(model, domain, pool, batch_size=512)
    assert [(g.sample_id, g.choices) for g in one] == [(g.sample_id, g.choices) for g in many]
    for a, b in zip(one, many, strict=True):
        assert math.isclose(a.uncertainty, b.uncertainty, rel_tol=1e-4, abs_tol=1e-6)


@pytest.mark.parametrize(
    ("kind", "options"),
    [("aog_lstm", {}), ("aog_lstm_ours", {}), ("aog_lstm_ours", {"lstm_in_scorer": True})],
)
def test_step_by_step_decoding_matches_teacher_forcing_on_its_own_choices(kind, options, tmp_path):
    """The incremental decoder (one or-node a step, states looked up) and the teacher-forced
    forward pass must be the same function: fed the decoder's choices, forward reproduces
    its distributions. Checked on a domain with a 3-way or-node too."""
    for domain in (load_household(), tiny_domain(tmp_path / "tiny")):
        config = AOGLSTMConfig(**SMALL, **options)
        model = build_model(kind, config, domain, seed=3).eval()
        scene_source = household_split(1, 7)
        tasks = [domain.task_names[i % len(domain.task_names)] for i in range(len(scene_source))]
        scenes = [s.scene for s in scene_source]
        if domain.name == "tiny":
            scenes = [tiny_scene(domain, i) for i in range(len(tasks))]
        parses = predict_parses(model, tasks, scenes)
        choices = [parses.choices[i, : parses.lengths[i]].tolist() for i in range(len(tasks))]
        batch, targets = encode_batch(model.codec, tasks, scenes, choices)
        with torch.no_grad():
            probs = model(batch, targets)[0].softmax(-1)
        width = probs.shape[1]
        assert torch.allclose(
            probs[batch.mask], parses.distributions[:, :width][batch.mask], atol=1e-5
        )


@pytest.mark.parametrize("batch", [1, 5, 64])
def test_scoring_every_parse_state_at_once_gives_the_step_decoders_parses(
    trained, batch, monkeypatch
):
    """Our AOG-LSTM without the LSTM scores a state from the state alone, so small batches
    score every state of their tasks in one pass and walk the table: the same choices,
    distributions and entropies (to float rounding) as deciding one or-node a step."""
    domain, model = trained
    samples = household_split(2, 8) + household_split(2, 9, seen=False)
    tasks = [domain.task_names[i % len(domain.task_names)] for i in range(len(samples))]
    scenes = [s.scene for s in samples]
    assert generate._scores_states_at_once(model)
    lengths = []
    for start in range(0, len(tasks), batch):
        part = tasks[start : start + batch], scenes[start : start + batch]
        at_once = predict_parses(model, *part)
        with monkeypatch.context() as patched:
            patched.setattr(generate, "MAX_STATES", -1)
            stepped = predict_parses(model, *part)
        assert torch.equal(at_once.choices, stepped.choices)
        assert torch.equal(at_once.lengths, stepped.lengths)
        # The same arithmetic over more rows: equal up to float rounding.
        assert torch.allclose(at_once.distributions, stepped.distributions, rtol=0, atol=1e-6)
        assert torch.allclose(at_once.entropy, stepped.entropy, rtol=0, atol=1e-6)
        lengths += at_once.lengths.tolist()
    assert len(set(tasks)) == len(domain.tasks) and max(lengths) >= 4 and min(lengths) >= 1


@pytest.mark.parametrize("max_states", [-1, generate.MAX_STATES])
def test_a_planners_choices_are_the_parses_choices_and_their_probabilities(
    trained, max_states, monkeypatch
):
    """predict_choices (what the planner reads): per sample, the parse's choices and the
    probability each had in its distribution, exactly, in one pass and step by step."""
    domain, model = trained
    samples = household_split(2, 8)
    tasks = [domain.task_names[i % len(domain.task_names)] for i in range(len(samples))]
    scenes = [s.scene for s in samples]
    monkeypatch.setattr(generate, "MAX_STATES", max_states)
    for batch in (1, 7):
        for start in range(0, len(tasks), batch):
            part = tasks[start : start + batch], scenes[start : start + batch]
            parses = predict_parses(model, *part)
            chosen = predict_choices(model, *part)
            for i, (choices, probs) in enumerate(chosen):
                n = int(parses.lengths[i])
                assert choices == parses.choices[i, :n].tolist()
                dist = parses.distributions[i, :n].tolist()
                assert probs == [dist[t][c] for t, c in enumerate(choices)]


def test_bad_arguments_are_refused(trained, tmp_path):
    domain, model = trained
    with pytest.raises(ValueError, match="batch_size=0"):
        generate_samples(model, domain, _pool(1, 0), batch_size=0)
    with pytest.raises(ValueError, match="another domain"):
        generate_samples(model, tiny_domain(tmp_path / "tiny"), _pool(1, 0))
    with pytest.raises(ValueError, match="unknown task 'fly'"):
        generate_samples(model, domain, [PoolItem("fly", _pool(1, 0)[0].scene)])
    assert generate_samples(model, domain, []) == []
