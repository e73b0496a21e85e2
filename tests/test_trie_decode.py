"""The one-pass constrained decoder (ml/trie_decode.py) answers exactly as the step-by-step one.

Same plans, same lengths; the same p up to float rounding (the recurrent network runs over
whole paths instead of one step at a time, so its sums are taken in another order).
"""

from __future__ import annotations

import pytest
import torch
from action_helpers import domain, splits, tiny_config

from ml import trie_decode
from ml.decode import compile_domain, decode
from ml.encode.plans import encode_features
from ml.planner import Planner
from ml.train.action_lstm import train_action_lstm

KINDS = ["action_lstm_ours", "action_lstm", "rnn_ours"]


@pytest.fixture(scope="module", params=KINDS)
def model(request):  # type: ignore[no-untyped-def]
    kind = request.param
    data = splits()
    # Enough epochs that every kind plans past an early stop (checked below).
    config = tiny_config(epochs=8)
    return train_action_lstm(
        domain(), data["train"][:80], [], data["val"][:10], config, seed=0, kind=kind
    ).model.eval()


def _items(per_task: int = 6) -> list:
    """Up to `per_task` scenes of every task of the val and unseen-test splits."""
    data = splits()
    taken: dict[str, int] = {}
    items = []
    for sample in data["val"] + data["test_unseen"]:
        if taken.get(sample.task, 0) < per_task:
            taken[sample.task] = taken.get(sample.task, 0) + 1
            items.append((sample.task, sample.scene))
    return items


@pytest.mark.parametrize("batch", [1, 7])
def test_the_one_pass_decoder_gives_the_step_decoders_plans_and_probabilities(model, batch) -> None:  # type: ignore[no-untyped-def]
    planner = Planner(domain(), action_model=model)
    index, automaton = compile_domain(domain())
    items = _items()
    assert trie_decode.supports(model)
    lengths, tasks_seen = [], set()
    with torch.inference_mode():
        for start in range(0, len(items), batch):
            chunk = items[start : start + batch]
            tasks = [t for t, _ in chunk]
            features = encode_features(
                domain(), planner.scene_encoder, tasks, [s for _, s in chunk]
            )
            old = decode(model, features, tasks, index, decoder="constrained", automaton=automaton)
            new = trie_decode.decode_trie(model, features, tasks, index, automaton)
            assert new.lengths.tolist() == old.lengths.tolist(), tasks
            for new_steps, old_steps in zip(new.plans(), old.plans(), strict=True):
                assert [a for a, _ in new_steps] == [a for a, _ in old_steps], tasks
                assert [p for _, p in new_steps] == pytest.approx(
                    [p for _, p in old_steps], abs=1e-5
                )
            lengths += old.lengths.tolist()
            tasks_seen.update(tasks)
    # The comparison covered long plans and most tasks, not only early stops.
    assert max(lengths) >= 6 and len(tasks_seen) == len(domain().tasks)


def test_the_planner_takes_the_one_pass_decoder_for_small_batches_only(model) -> None:  # type: ignore[no-untyped-def]
    _, automaton = compile_domain(domain())
    items = _items()
    assert trie_decode.fits(model, automaton, [items[0][0]])
    many = [t for t, _ in items] * 40
    assert not trie_decode.fits(model, automaton, many)
    planner = Planner(domain(), action_model=model)
    alone = [planner.plan_batch([item])[0] for item in items[:20]]
    together = planner.plan_batch(items[:20] * 40)[:20]  # step by step
    for a, b in zip(alone, together, strict=True):
        assert a.plan == b.plan and a.valid_parse and a.feasible == b.feasible
        assert [p for _, p in a.steps] == pytest.approx([p for _, p in b.steps], abs=1e-5)


def test_every_state_of_every_task_is_scored_once() -> None:
    _, automaton = compile_domain(domain())
    tries = trie_decode.task_tries(automaton)
    assert set(tries) == set(domain().tasks)
    every = torch.cat([t.states for t in tries.values()])
    # Each task's trie is its own part of the automaton (state 0 is the dead state).
    assert sorted(every.tolist()) == list(range(1, automaton.n_states))
    for trie in tries.values():
        steps = trie.prev_action.shape[1]
        assert trie.representative.max() < trie.prev_action.shape[0] * steps
