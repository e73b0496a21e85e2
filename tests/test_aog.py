"""AOG operations on the 15 household graphs: parses, plans, pruning, next actions."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ml.domain.aog import OR, AtomicAction
from ml.domain.errors import ChoiceError, PlanError
from ml.encode.aog import AOGEncoder
from ml.household import load_household

DOMAIN = load_household()
TASKS = list(DOMAIN.tasks.values())
ENCODER = AOGEncoder(DOMAIN.max_nodes, DOMAIN.vocabulary)


def plan_text(aog, choices):
    return [str(a) for a in aog.plan(choices)]


def test_the_household_domain_has_the_specs_15_tasks():
    assert [t.index for t in TASKS] == list(range(1, 16))
    assert [t.name for t in TASKS if not t.seen] == [
        "make_tea_pot",
        "get_hot_water_dispenser",
        "pour_water_dispenser",
    ]


def test_every_root_chooses_between_the_plan_and_task_fail():
    for task in TASKS:
        assert task.aog.nodes[0].type == OR
        assert plan_text(task.aog, [1]) == ["task_fail(task_fail)"]


def test_pour_water_first_parse_is_the_longest_dispenser_plan():
    aog = DOMAIN.task("pour_water").aog
    assert plan_text(aog, [0, 0, 0, 0, 0]) == [
        "move_to(cup)",
        "grasp(cup)",
        "pour_away(water)",
        "move_to(water_dispenser)",
        "pour_into(cup)",
        "hold(cup)",
    ]
    # Branch 1 at AddWater goes to the pot, whose Reach is the next or-node.
    assert plan_text(aog, [0, 1, 1, 1, 1]) == [
        "grasp(cup)",
        "grasp(pot)",
        "pour_into(cup)",
        "place_back(pot)",
        "hold(cup)",
    ]


def test_or_nodes_are_visited_only_inside_chosen_branches():
    aog = DOMAIN.task("pour_water").aog
    labels = [aog.or_node_label(i) for i in aog.walk([0, 0, 0, 1, 0]).or_nodes]
    assert labels == ["Task", "Reach(cup)", "EmptyCup", "AddWater", "Reach(pot)"]
    assert aog.walk([0, 0, 0]).next_or_node is not None
    assert aog.or_node_label(aog.walk([0, 0, 0]).next_or_node) == "AddWater"


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_every_parse_round_trips_plan_to_choices(task):
    for choices in task.aog.parses():
        plan = task.aog.plan(choices)
        assert task.aog.choices_for_plan(plan) == choices
        assert task.aog.choices_for_plan([str(a) for a in plan]) == choices


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_next_actions_agree_with_the_enumerated_parses(task):
    plans = {tuple(task.aog.plan(c)) for c in task.aog.parses()}
    prefixes = {p[:k] for p in plans for k in range(len(p) + 1)}
    for prefix in prefixes:
        expected = {
            (p[len(prefix)] if len(p) > len(prefix) else None)
            for p in plans
            if p[: len(prefix)] == prefix
        }
        assert task.aog.next_actions(prefix) == expected


def test_a_plan_outside_the_grammar_names_the_step():
    aog = DOMAIN.task("clean_board").aog
    with pytest.raises(PlanError, match=r"step 2 'grasp\(board\)'.*allowed: grasp\(eraser\)"):
        aog.choices_for_plan(["move_to(eraser)", "grasp(board)"])
    with pytest.raises(PlanError, match="ends after 2 steps"):
        aog.choices_for_plan(["move_to(eraser)", "grasp(eraser)"])


@pytest.mark.parametrize("task", TASKS, ids=lambda t: t.name)
def test_a_wrong_plan_is_refused_where_the_step_by_step_search_refused_it(task):
    """The error names the step and the allowed actions exactly as checking every prefix with
    next_actions does (the definition), for each parse cut short, extended or changed."""
    plans = [tuple(task.aog.plan(c)) for c in task.aog.parses()]
    wrong = AtomicAction("grasp", "task_fail")
    for plan in plans:
        for bad in (plan[:-1], plan + (plan[-1],), plan[:1] + (wrong,) + plan[1:]):
            if bad in plans:
                continue
            k = max(k for k in range(len(bad) + 1) if task.aog.next_actions(bad[:k]))
            allowed = task.aog.next_actions(bad[:k])
            with pytest.raises(PlanError) as refused:
                task.aog.choices_for_plan(bad)
            names = ", ".join(sorted(str(a) for a in allowed if a is not None))
            if k == len(bad):
                assert f"ends after {k} steps" in str(refused.value)
            else:
                assert f"step {k + 1} {str(bad[k])!r} is not allowed here" in str(refused.value)
            assert names in str(refused.value)


@pytest.mark.timeout(60)
def test_a_plan_of_300000_steps_is_refused_at_once():
    """A JSONL import may carry any plan: checking it costs its length, not its length squared
    (a 300,000-step plan took minutes, holding the import's write lock)."""
    aog = DOMAIN.task("clean_board").aog
    long_plan = ["move_to(eraser)", "grasp(eraser)"] + ["move_to(board)"] * 300_000
    with pytest.raises(PlanError, match=r"step 4 'move_to\(board\)' is not allowed here"):
        aog.choices_for_plan(long_plan)
    plan = aog.plan(aog.parses()[0])
    with pytest.raises(PlanError, match=rf"step {len(plan) + 1} "):
        aog.choices_for_plan(plan + plan * 100_000)


def test_bad_choices_name_the_or_node_and_the_allowed_range():
    aog = DOMAIN.task("clean_board").aog
    with pytest.raises(ChoiceError, match=r"Reach\(eraser\).*is 2; allowed: 0..1"):
        aog.validate_choices([0, 2])
    with pytest.raises(ChoiceError, match="incomplete"):
        aog.validate_choices([0])
    with pytest.raises(ChoiceError, match="complete after 1"):
        aog.validate_choices([1, 0])


def _choices_strategy(task):
    return st.sampled_from(task.aog.parses())


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_pruning_zeroes_exactly_the_unchosen_subtrees(data):
    task = data.draw(st.sampled_from(TASKS))
    aog = task.aog
    choices = data.draw(_choices_strategy(task))
    k = data.draw(st.integers(0, len(choices)))
    prefix = choices[:k]
    kept = aog.kept_mask(prefix)
    # A node is pruned iff an ancestor or-node was decided and the node is under another branch.
    walk = aog.walk(prefix)
    expected = np.ones(len(aog), dtype=bool)
    decided = dict(zip(walk.or_nodes, prefix, strict=True))
    parent = {c: n.index for n in aog.nodes for c in n.children}
    for node in aog.nodes:
        child, up = node.index, parent.get(node.index)
        while up is not None:
            if up in decided and aog.nodes[up].children[decided[up]] != child:
                expected[node.index] = False
            child, up = up, parent.get(up)
    assert (kept == expected).all()

    enc = ENCODER.encode(aog, kept)
    n = ENCODER.max_nodes
    assert enc.shape == (ENCODER.dim,) == (n * n + n * 29,)
    adjacency = enc[: n * n].reshape(n, n)
    features = enc[n * n :].reshape(n, 29)
    pruned = np.flatnonzero(~kept)
    assert not adjacency[pruned].any() and not adjacency[:, pruned].any()
    assert not features[pruned].any()
    # Kept nodes keep exactly one type bit, and padding rows are zero.
    assert (features[np.flatnonzero(kept), :3].sum(axis=1) == 1).all()
    assert not features[len(aog) :].any()
    assert set(np.unique(adjacency)) <= {0.0, 1.0, 2.0}


def test_encoding_marks_and_and_or_connections():
    aog = DOMAIN.task("clean_board").aog
    n = ENCODER.max_nodes
    adjacency = ENCODER.encode(aog)[: n * n].reshape(n, n)
    root, plan = aog.nodes[0], aog.nodes[1]
    assert adjacency[0, root.children[0]] == 2.0  # or-connection from the root
    assert adjacency[plan.index, plan.children[0]] == 1.0  # and-connection from the plan
    leaf = aog.nodes[root.children[1]]
    assert leaf.atomic == AtomicAction("task_fail", "task_fail")
    features = ENCODER.encode(aog)[n * n :].reshape(n, 29)
    assert features[leaf.index, 2] == 1.0  # leaf type
    assert features[leaf.index, 3 + 12] == 1.0  # task_fail action token
    assert features[leaf.index, 3 + 13 + 12] == 1.0  # task_fail object token
    assert not features[0, 3:].any()  # or-node: zeros after its type


def test_parse_counts_match_the_graphs():
    counts = {t.name: len(t.aog.parses()) for t in TASKS}
    # Task 1: Reach(cup) x Reach(bowl) + task_fail = 5; task 2: 2*2*2*2*(4+4) + 1 = 129.
    assert counts["pour_cup_into_bowl"] == 5
    assert counts["make_tea"] == 129
    assert counts["wash_clothes_in_machine"] == 5
