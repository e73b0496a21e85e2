"""Our AOG-LSTM's leaf feasibility and branch scores (ml/models/aog_scores.py,
ml/models/aog_lstm_ours.py): planning runs them as TorchScript, training eagerly; both must
give the same logits, to the bit, and each planning function must really script (a failure
to script falls back to the eager function: the same answers, at the old speed)."""

from __future__ import annotations

import pytest
import torch
from aog_helpers import household_split

from ml.encode.parses import encode_batch
from ml.household import load_household
from ml.models import build_model
from ml.models.aog_logic import _soft_logic
from ml.models.aog_lstm_ours import branch_inputs
from ml.models.aog_scores import (
    PAIRS_READ,
    RELATION,
    context_pairs,
    leaf_logit,
    leaf_logit_by_pairs,
    leaf_logit_in_scene,
    linear_branch_score,
)
from ml.models.aog_task_scores import task_branch_logits
from ml.models.config import AOGLSTMConfig
from ml.models.scripting import planning_version, scripted


@pytest.mark.parametrize(
    "fn",
    [
        leaf_logit,
        leaf_logit_in_scene,
        leaf_logit_by_pairs,
        linear_branch_score,
        branch_inputs,
        _soft_logic,
        task_branch_logits,
    ],
)
def test_every_planning_function_scripts(fn) -> None:
    assert isinstance(scripted(fn), torch.jit.ScriptFunction)
    assert planning_version(fn) is fn  # gradients are on here: training's eager function
    with torch.inference_mode():
        assert planning_version(fn) is scripted(fn)


@pytest.mark.parametrize("density", [0.0, 0.2, 0.7, 1.0])
def test_the_involved_pairs_give_the_whole_tables_logits_to_the_bit(density) -> None:
    """A batch's leaf logits from only the (leaf, object) pairs its context involves are the
    whole relation table's, bit for bit, however many objects a leaf involves."""
    generator = torch.Generator().manual_seed(int(density * 10))
    rows, leaves, n_o, s, batch = 5, 7, 6, 4, 40

    def draw(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=generator)

    context = (torch.rand(rows, leaves, n_o, generator=generator) < density).float()
    leaf_object = torch.randint(0, n_o + 1, (rows, leaves), generator=generator)
    involved = (context + torch.rand(rows, leaves, n_o, generator=generator).round()).clamp(max=1)
    every_row = (leaf_object, context, draw(rows, leaves, s), draw(rows, leaves),
                 draw(rows, leaves), draw(rows, leaves, n_o, s), involved)  # fmt: skip
    pairs = context_pairs(every_row[RELATION], context)
    assert pairs is not None
    index = torch.randint(0, rows, (batch,), generator=generator)
    state = torch.cat([draw(batch, n_o, s).relu(), torch.zeros(batch, 1, s)], 1)
    extra = (draw(n_o, s), torch.tensor(-3.0), (torch.arange(n_o) % 2).float(), n_o)
    whole = leaf_logit_in_scene(state, tuple(t[index] for t in every_row), *extra)
    terms = tuple(t[:0] if k in PAIRS_READ else t[index] for k, t in enumerate(every_row))
    by_pairs = leaf_logit_by_pairs(state, terms, tuple(t[index] for t in pairs), *extra)
    assert torch.equal(whole, by_pairs)
    with torch.inference_mode():  # and as planning runs them, scripted
        assert torch.equal(
            scripted(leaf_logit_in_scene)(state, tuple(t[index] for t in every_row), *extra),
            scripted(leaf_logit_by_pairs)(state, terms, tuple(t[index] for t in pairs), *extra),
        )
    # A context other than 0 and 1 has no pairs: the whole table is read.
    assert context_pairs(every_row[RELATION], context * 0.5 + 0.25) is None


def _model(scorer_hidden: int):
    domain = load_household()
    config = AOGLSTMConfig(hidden=32, feature_hidden=32, scorer_hidden=scorer_hidden)
    model = build_model("aog_lstm_ours", config, domain).eval()
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():  # weights away from their initial zeros, so every input counts
        for parameter in model.parameters():
            parameter.add_(torch.randn(parameter.shape, generator=generator))
    return domain, model


@pytest.mark.parametrize("scorer_hidden", [0, 8])
@pytest.mark.parametrize("batch", [1, 15])
def test_planning_and_training_score_every_parse_state_alike(scorer_hidden, batch) -> None:
    domain, model = _model(scorer_hidden)
    samples = household_split(1, 3) + household_split(1, 4, seen=False)
    tasks = [s.task for s in samples][:batch]
    scenes = [s.scene for s in samples][:batch]
    encoded, _ = encode_batch(model.codec, tasks, scenes)
    per_item = [model.states.of_task(r) for r in encoded.rows.tolist()]
    width = max(map(len, per_item))
    states = torch.tensor([ids + ids[:1] * (width - len(ids)) for ids in per_item])  # (B, S)

    def scores() -> tuple[torch.Tensor, torch.Tensor]:
        ctx = model.begin(encoded)
        return ctx["feasibility"], model._scores(ctx, states, None)

    trained_feasibility, trained = scores()
    with torch.inference_mode():
        planned_feasibility, planned = scores()
    assert trained.requires_grad and not planned.requires_grad
    assert torch.equal(trained_feasibility.detach(), planned_feasibility)
    assert torch.equal(trained.detach(), planned)
    # Not a constant: the scores tell branches and scenes apart.
    real = planned[planned > -1e8]
    assert real.std() > 0.1 and len(set(tasks)) == batch


def test_planning_reads_the_weights_as_they_are_now() -> None:
    """The leaves' task-only terms are cached while planning; a weight that changes (an
    optimiser step, a loaded state dict) changes the next plan's feasibility as it would
    without the cache."""
    domain, model = _model(0)
    samples = household_split(1, 3)[:4]
    encoded, _ = encode_batch(model.codec, [s.task for s in samples], [s.scene for s in samples])

    def feasibility() -> tuple[torch.Tensor, torch.Tensor]:
        eager = model.begin(encoded)["feasibility"].detach()
        with torch.inference_mode():
            planned = model.begin(encoded)["feasibility"]
            alone = model.begin(encoded.index(torch.tensor([2])))["feasibility"]
        assert torch.equal(alone[0], planned[2])
        return eager, planned

    eager, planned = feasibility()
    assert torch.equal(eager, planned)
    optimiser = torch.optim.SGD(model.feasibility.parameters(), lr=0.5)
    optimiser.zero_grad()
    model.begin(encoded)["feasibility"].sum().backward()
    optimiser.step()
    stepped, planned_after = feasibility()
    assert not torch.equal(stepped, eager)
    assert torch.equal(stepped, planned_after)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    with torch.no_grad():
        model.feasibility.bias.weight.add_(1.0)
    assert not torch.equal(feasibility()[1], planned_after)
    model.load_state_dict(state)
    assert torch.equal(feasibility()[1], planned_after)


def test_one_scene_over_its_tasks_states_scores_as_training_does() -> None:
    """Planning one scene scores its task's own state list with the task-only terms cached
    (ml/models/aog_task_scores.py): the same logits as the general path, before and after
    the weights change."""
    domain, model = _model(0)
    samples = household_split(1, 3)[:6] + household_split(1, 4, seen=False)[:3]

    def check() -> list[torch.Tensor]:
        out = []
        for sample in samples:
            encoded, _ = encode_batch(model.codec, [sample.task], [sample.scene])
            ids, _ = model.states.task_index(int(encoded.rows[0]))
            trained = model._scores(model.begin(encoded), ids[None], None).detach()
            with torch.inference_mode():
                planned = model._scores(model.begin(encoded), ids[None], None)
                copied = model._scores(model.begin(encoded), ids[None].clone(), None)
            assert torch.equal(trained, planned) and torch.equal(trained, copied), sample.task
            out.append(planned)
        return out

    before = check()
    with torch.no_grad():
        model.scorer.distance.weight.add_(0.5)
    after = check()
    assert not all(torch.equal(a, b) for a, b in zip(before, after, strict=True))
    assert model._task_terms._rows  # the cached path ran
