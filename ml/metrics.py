"""The paper's metrics (§VI-B) plus two of ours, for predicted plans against annotated ones.

How steps are counted (the paper is silent when lengths differ): the predicted plan is
compared with the annotated one position by position, over the annotated plan's steps. A
step the prediction does not reach (it stopped early) counts as wrong; steps a prediction has
beyond the annotated plan's end are not counted in the step-wise accuracies (their
denominator is the annotated steps), but they make the sequence wrong.

- primitive-action accuracy: the fraction of annotated steps whose action is predicted at that
  step; per class by the annotated action (task_fail is a class, as in the paper's Table I);
- object accuracy: the same for objects;
- atomic-action accuracy: both right; `mean_atomic_accuracy` is the mean over the annotated
  atomic-action classes of their accuracy (the paper's Table II);
- sequence accuracy: the whole plan equal, length included; per task and overall;
- success rate: the plan reaches the task's goal in the simulator (household domain only);
- valid-parse rate: the plan is the plan of some parse of the task's AOG.

`evaluate(model, domain, samples, decoder)` plans with ml.planner and scores with
`score_plans`.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from typing import Any

from ml.domain.aog import AtomicAction
from ml.planner import Planner
from ml.samples import PlanSample


def _ratio(num: float, den: float) -> float | None:
    return num / den if den else None


def score_plans(
    domain: Any,
    samples: Sequence[PlanSample],
    predicted: Sequence[Sequence[AtomicAction]],
    *,
    valid: Sequence[bool] | None = None,
    success: Sequence[bool] | None = None,
) -> dict[str, Any]:
    """The metrics of `predicted` (one plan per sample); `valid`/`success` when known."""
    if len(samples) != len(predicted):
        raise ValueError(f"{len(samples)} samples but {len(predicted)} predicted plans")
    action_hit: dict[str, list[int]] = defaultdict(lambda: [0, 0])  # class -> [right, total]
    object_hit: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    atomic_hit: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    seq_hit: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for sample, plan in zip(samples, predicted, strict=True):
        truth = sample.plan
        for t, step in enumerate(truth):
            guess = plan[t] if t < len(plan) else None
            a_ok = guess is not None and guess.action == step.action
            o_ok = guess is not None and guess.object == step.object
            for table, key, ok in (
                (action_hit, step.action, a_ok),
                (object_hit, step.object, o_ok),
                (atomic_hit, str(step), a_ok and o_ok),
            ):
                table[key][0] += ok
                table[key][1] += 1
        seq = seq_hit[sample.task]
        seq[0] += tuple(plan) == tuple(truth)
        seq[1] += 1

    def overall(table: dict[str, list[int]]) -> float | None:
        return _ratio(sum(v[0] for v in table.values()), sum(v[1] for v in table.values()))

    def per_class(table: dict[str, list[int]], order: Sequence[str]) -> dict[str, float]:
        known = [k for k in order if k in table] + sorted(k for k in table if k not in order)
        return {k: table[k][0] / table[k][1] for k in known}

    vocab = domain.vocabulary
    task_order = list(domain.tasks)
    atomic_per_class = {k: v[0] / v[1] for k, v in sorted(atomic_hit.items())}
    out: dict[str, Any] = {
        "n": len(samples),
        "action_accuracy": overall(action_hit),
        "action_accuracy_per_class": per_class(action_hit, vocab.action_tokens),
        "object_accuracy": overall(object_hit),
        "object_accuracy_per_class": per_class(object_hit, vocab.object_tokens),
        "atomic_accuracy": overall(atomic_hit),
        "mean_atomic_accuracy": (
            sum(atomic_per_class.values()) / len(atomic_per_class) if atomic_per_class else None
        ),
        "atomic_accuracy_per_class": atomic_per_class,
        "sequence_accuracy": overall(seq_hit),
        "sequence_accuracy_per_task": per_class(seq_hit, task_order),
        "valid_parse_rate": _ratio(sum(valid), len(valid)) if valid is not None else None,
        "success_rate": _ratio(sum(success), len(success)) if success is not None else None,
    }
    if success is not None:
        by_task: dict[str, list[int]] = defaultdict(lambda: [0, 0])
        for sample, ok in zip(samples, success, strict=True):
            by_task[sample.task][0] += bool(ok)
            by_task[sample.task][1] += 1
        out["success_rate_per_task"] = per_class(by_task, task_order)
    return out


def decision_errors(
    domain: Any, samples: Sequence[PlanSample], predicted: Sequence[Sequence[AtomicAction]]
) -> dict[str, dict[str, Any]]:
    """Where plans go wrong, by or-node: for each or-node label (e.g. `Reach(bowl)`, `Task`
    = the root's feasible/infeasible choice) how often a prediction reached it with every
    earlier decision right, and how often it then chose another branch. A prediction that is
    not a parse counts under `(not a parse)`."""
    table: dict[str, list[int]] = defaultdict(lambda: [0, 0])  # label -> [reached, wrong]
    for sample, plan in zip(samples, predicted, strict=True):
        aog = domain.tasks[sample.task].aog
        truth = aog.choices_for_plan(sample.plan)
        try:
            guess = aog.choices_for_plan(plan)
        except ValueError:
            table["(not a parse)"][0] += 1
            table["(not a parse)"][1] += 1
            continue
        for k, choice in enumerate(truth):
            label = aog.or_node_label(aog.walk(truth[:k]).next_or_node)
            table[label][0] += 1
            if k >= len(guess) or guess[k] != choice:
                table[label][1] += 1
                break
    return {
        label: {"reached": r, "wrong": w, "accuracy": 1 - w / r}
        for label, (r, w) in sorted(table.items(), key=lambda kv: -kv[1][1])
    }


def simulate(
    domain: Any, samples: Sequence[PlanSample], plans: Sequence[Sequence[AtomicAction]]
) -> list[bool] | None:
    """Success of each plan in the household simulator; None for another domain (the
    household package is not even imported for one)."""
    if domain.name != "household":
        return None
    # Only the bundled domain has a simulator: imported here so that importing the generic
    # metrics never loads a domain package.
    from ml.household import load_household
    from ml.household.simulator import execute

    if domain.hash() != load_household().hash():
        return None
    return [
        bool(execute(s.task, s.scene, list(plan)).success)
        for s, plan in zip(samples, plans, strict=True)
    ]


def evaluate(
    model: Any,
    domain: Any,
    samples: Sequence[PlanSample],
    decoder: str = "constrained",
    *,
    batch_size: int = 1024,
    with_success: bool = True,
    with_decisions: bool = False,
) -> dict[str, Any]:
    """Plan every sample with `model` (any kind: sequence models, NN, the AOG-LSTM) and score;
    `with_decisions` adds where the plans go wrong, by or-node (`decision_errors`)."""
    planner = Planner.for_model(domain, model)
    items = [(s.task, s.scene) for s in samples]
    results = []
    for start in range(0, len(items), batch_size):
        results.extend(planner.plan_batch(items[start : start + batch_size], decoder=decoder))
    plans = [[step for step, _ in r.steps] for r in results]
    success = simulate(domain, samples, plans) if with_success else None
    metrics = score_plans(
        domain, samples, plans, valid=[r.valid_parse for r in results], success=success
    )
    metrics["decoder"] = planner.resolve_decoder(decoder)
    if with_decisions:
        metrics["decision_errors"] = decision_errors(domain, samples, plans)
    return metrics
