"""Decoding: the prefix automaton matches the AOGs, constrained decoding never leaves them."""

from __future__ import annotations

import pytest
import torch
from action_helpers import domain
from hypothesis import given, settings
from hypothesis import strategies as st

from ml.decode import SMALL_BATCH, PrefixAutomaton, compile_domain, decode
from ml.domain.aog import TASK_FAIL_ACTION, AtomicAction
from ml.encode.plans import AtomicIndex


class ScriptedModel:
    """A step model whose scores come from a seeded generator (or a fixed preference)."""

    def __init__(self, n_ids: int, seed: int = 0, prefer: int | None = None) -> None:
        self.n_ids, self.prefer = n_ids, prefer
        self.generator = torch.Generator().manual_seed(seed)

    def begin(self, features):  # type: ignore[no-untyped-def]
        return len(features["task"])

    def step(self, state, prev_action, prev_object, graph=None):  # type: ignore[no-untyped-def]
        scores = torch.randn(state, self.n_ids, generator=self.generator) * 5
        if self.prefer is not None:
            scores[:, self.prefer] += 100.0
        return torch.log_softmax(scores, dim=1), state


def _features(n: int) -> dict[str, torch.Tensor]:
    return {"task": torch.zeros(n, 1)}


def test_automaton_agrees_with_aog_next_actions_on_every_prefix() -> None:
    d = domain()
    _, automaton = compile_domain(d)
    checked = 0
    for task in d.tasks.values():
        for plan in task.aog.parse_plans():
            for k in range(len(plan) + 1):
                assert automaton.next_actions(task.name, plan[:k]) == task.aog.next_actions(
                    plan[:k]
                )
                checked += 1
    assert checked > 1000
    # off the grammar: nothing is allowed
    assert automaton.next_actions("make_tea", [AtomicAction("clean", "board")]) == set()


def test_is_valid_matches_choices_for_plan() -> None:
    d = domain()
    _, automaton = compile_domain(d)
    task = d.tasks["pour_water"]
    good = task.aog.parse_plans()[3]
    assert automaton.is_valid(["pour_water"] * 4, [good, good[:-1], [TASK_FAIL_ACTION], []]) == [
        True,
        False,
        True,
        False,
    ]


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1), task_ids=st.lists(st.integers(0, 14), min_size=1, max_size=12)
)
def test_constrained_decoding_never_leaves_the_grammar(seed: int, task_ids: list[int]) -> None:
    d = domain()
    index, automaton = compile_domain(d)
    names = list(d.tasks)
    tasks = [names[i] for i in task_ids]
    model = ScriptedModel(index.stop + 1, seed)
    decoded = decode(model, _features(len(tasks)), tasks, index, automaton=automaton)
    for task, plan in zip(tasks, decoded.plans(), strict=True):
        steps = [a for a, _ in plan]
        d.tasks[task].aog.choices_for_plan(steps)  # raises PlanError when not a parse
        assert all(0.0 < p <= 1.0 for _, p in plan)


def test_constrained_takes_the_best_allowed_step_and_stops_only_when_complete() -> None:
    d = domain()
    index, automaton = compile_domain(d)
    # A model that wants to stop at once: constrained must still finish a parse, and with
    # stop unavailable it must take the best allowed atomic action at each step.
    wants_stop = ScriptedModel(index.stop + 1, seed=1, prefer=index.stop)
    decoded = decode(
        wants_stop, _features(2), ["make_tea", "clean_board"], index, automaton=automaton
    )
    for task, plan in zip(["make_tea", "clean_board"], decoded.plans(), strict=True):
        assert plan, "stop is not allowed before the parse is complete"
        d.tasks[task].aog.choices_for_plan([a for a, _ in plan])
    # Greedy follows the model: it stops at once and the plan is empty (not a valid parse).
    greedy = decode(
        ScriptedModel(index.stop + 1, seed=1, prefer=index.stop),
        _features(2),
        ["make_tea", "clean_board"],
        index,
        decoder="greedy",
    )
    assert greedy.lengths.tolist() == [0, 0]


def test_constrained_follows_a_preferred_allowed_action() -> None:
    d = domain()
    index, automaton = compile_domain(d)
    fail = index.id_of(TASK_FAIL_ACTION)
    decoded = decode(
        ScriptedModel(index.stop + 1, prefer=fail),
        _features(3),
        ["pour_water", "make_tea", "wash_clothes_in_machine"],
        index,
        automaton=automaton,
    )
    assert [[a for a, _ in plan] for plan in decoded.plans()] == [[TASK_FAIL_ACTION]] * 3


def test_greedy_can_leave_the_grammar_and_is_capped() -> None:
    d = domain()
    index, automaton = compile_domain(d)
    off = index.id_of(AtomicAction("clean", "board"))
    decoded = decode(
        ScriptedModel(index.stop + 1, prefer=off),
        _features(1),
        ["make_tea"],
        index,
        decoder="greedy",
        max_steps=6,
    )
    plan = [a for a, _ in decoded.plans()[0]]
    assert plan == [AtomicAction("clean", "board")] * 6
    assert automaton.is_valid(["make_tea"], [plan]) == [False]


def test_bad_decoder_and_unknown_task_are_refused() -> None:
    d = domain()
    index, automaton = compile_domain(d)
    model = ScriptedModel(index.stop + 1)
    with pytest.raises(ValueError, match="constrained, greedy"):
        decode(model, _features(1), ["make_tea"], index, decoder="beam", automaton=automaton)
    with pytest.raises(ValueError, match="unknown task 'nope'"):
        decode(model, _features(1), ["nope"], index, automaton=automaton)


def test_atomic_index_round_trip_and_errors() -> None:
    vocab = domain().vocabulary
    index = AtomicIndex(vocab.action_tokens, vocab.object_tokens)
    for i in range(index.stop):
        assert index.id_of(index.atomic(i)) == i
    with pytest.raises(ValueError, match="outside the vocabulary"):
        index.id_of(AtomicAction("fly", "cup"))


def test_automaton_state_count_is_a_trie() -> None:
    d = domain()
    index = AtomicIndex(d.vocabulary.action_tokens, d.vocabulary.object_tokens)
    automaton = PrefixAutomaton(d, index)
    distinct_prefixes = {
        (t.name, plan[:k])
        for t in d.tasks.values()
        for plan in t.aog.parse_plans()
        for k in range(len(plan) + 1)
    }
    # one state per distinct (task, prefix), plus the dead state
    assert automaton.n_states == len(distinct_prefixes) + 1


def test_tensor_validity_matches_the_list_version() -> None:
    d = domain()
    index, automaton = compile_domain(d)
    tasks, plans = [], []
    for task in d.tasks.values():
        for plan in task.aog.parse_plans()[:3]:
            tasks += [task.name] * 3
            plans += [plan, plan[:-1], (*plan, plan[0])]
    width = max(len(p) for p in plans)
    ids = torch.full((len(plans), width), index.stop, dtype=torch.long)
    for i, plan in enumerate(plans):
        ids[i, : len(plan)] = torch.tensor([index.id_of(a) for a in plan])
    lengths = torch.tensor([len(p) for p in plans])
    got = automaton.valid_ids(tasks, ids, lengths).tolist()
    assert got == automaton.is_valid(tasks, plans)
    assert got[::3] == [True] * (len(plans) // 3)
    # A few plans at a time take the walk over lists: the same answers.
    assert len(plans) > SMALL_BATCH
    for start in range(0, len(plans), SMALL_BATCH):
        part = slice(start, start + SMALL_BATCH)
        small = automaton.valid_ids(tasks[part], ids[part], lengths[part]).tolist()
        assert small == got[part]
