"""The paper's metrics (§VI-B) with our counting rule, plus success and valid-parse rates."""

from __future__ import annotations

import pytest
from action_helpers import domain, splits

from ml.domain.aog import TASK_FAIL_ACTION, AtomicAction
from ml.metrics import decision_errors, evaluate, score_plans
from ml.samples import PlanSample
from ml.train.action_lstm import train_action_lstm

A = AtomicAction.parse


def _sample(task: str, plan: list[str]) -> PlanSample:
    scene = splits()["train"][0].scene
    return PlanSample(task, scene, tuple(A(s) for s in plan))


def test_step_accuracies_count_over_the_annotated_steps() -> None:
    truth = _sample("clean_board", ["move_to(eraser)", "grasp(eraser)", "move_to(board)"])
    other = _sample("pour_water", ["move_to(cup)", "grasp(cup)"])
    predicted = [
        # right, wrong object, then stops early (the third annotated step is missed)
        [A("move_to(eraser)"), A("grasp(board)")],
        # exact, plus an extra step: the extra step is not counted, but the sequence is wrong
        [A("move_to(cup)"), A("grasp(cup)"), A("hold(cup)")],
    ]
    m = score_plans(domain(), [truth, other], predicted)
    # actions: move_to ok, grasp ok, move_to missed | move_to ok, grasp ok -> 4/5
    assert m["action_accuracy"] == pytest.approx(4 / 5)
    # objects: eraser ok, eraser vs board wrong, board missed | cup ok, cup ok -> 3/5
    assert m["object_accuracy"] == pytest.approx(3 / 5)
    assert m["atomic_accuracy"] == pytest.approx(3 / 5)
    assert m["action_accuracy_per_class"] == {"move_to": 2 / 3, "grasp": 1.0}
    assert m["object_accuracy_per_class"]["eraser"] == pytest.approx(1 / 2)
    # atomic classes: move_to(eraser) 1, grasp(eraser) 0, move_to(board) 0, move_to(cup) 1,
    # grasp(cup) 1 -> mean 3/5
    assert m["mean_atomic_accuracy"] == pytest.approx(3 / 5)
    assert m["sequence_accuracy"] == 0.0
    assert m["sequence_accuracy_per_task"] == {"clean_board": 0.0, "pour_water": 0.0}


def test_task_fail_is_a_class_and_exact_plans_score_one() -> None:
    s = _sample("pour_water", ["task_fail(task_fail)"])
    m = score_plans(domain(), [s], [[TASK_FAIL_ACTION]], valid=[True], success=[False])
    assert m["action_accuracy_per_class"] == {"task_fail": 1.0}
    assert m["sequence_accuracy"] == 1.0 and m["valid_parse_rate"] == 1.0
    assert m["success_rate"] == 0.0
    with pytest.raises(ValueError, match="1 samples but 2 predicted"):
        score_plans(domain(), [s], [[], []])


def test_decision_errors_name_the_or_node() -> None:
    truth = _sample(
        "clean_board",
        [
            "move_to(eraser)",
            "grasp(eraser)",
            "move_to(board)",
            "clean(board)",
            "place_back(eraser)",
        ],
    )
    # skips move_to(board): the Reach(board) decision went the other way
    guess = [A("move_to(eraser)"), A("grasp(eraser)"), A("clean(board)"), A("place_back(eraser)")]
    errors = decision_errors(domain(), [truth, truth], [guess, [A("clean(board)")]])
    assert errors["Reach(board)"] == {"reached": 1, "wrong": 1, "accuracy": 0.0}
    assert errors["Reach(eraser)"]["reached"] == 1
    assert errors["(not a parse)"]["wrong"] == 1


def test_evaluate_nn_on_its_own_training_set_is_perfect() -> None:
    """The nearest neighbour of a training scene is itself: every metric is 1, and the
    oracle's plans succeed in the simulator."""
    train = splits()["train"][:60]
    model = train_action_lstm(domain(), train, kind="nn").model
    m = evaluate(model, domain(), train, decoder="constrained")
    assert m["sequence_accuracy"] == 1.0
    assert m["valid_parse_rate"] == 1.0
    assert m["success_rate"] == 1.0
    assert m["decoder"] == "nn"
