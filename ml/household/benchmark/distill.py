"""`aogplan bench distill`: the Action-LSTM (the student) against its teacher, the AOG-LSTM.

For each seed: the AOG-LSTM on the 215 annotations (the loop's schedule), its labels for the
pool, then one Action-LSTM per distillation weight (ActionLSTMConfig.distill: 0 = the
teacher's argmax labels, as before; w = w x the teacher's next-action distribution
(ml.distill) + (1 - w) x the label), all on the service's Action-LSTM schedule and seeds, so
that only the targets differ. Then a round of reviews: a simulated reviewer that always knows
the answer (the household oracle) reviews the `reviews` most uncertain samples (each becomes
an annotation weighing REVIEW_WEIGHT); the teacher is retrained, relabels the rest of the
pool, and the students again. Scored with the constrained decoder (the Action-LSTM alone) and
the AOG-LSTM's parse on val, test, test_unseen and the shifted test set
(ml.household.dataset.shifted_test) as `aogplan bench loop` scores them.

    aogplan bench distill [--quick] [--seeds 0,1] [--weights 0,0.5] [--out DIR]
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from ml.distill import with_next_actions
from ml.generate import generate_samples
from ml.household import load_household
from ml.household.benchmark.loop import FULL, QUICK, REVIEW_WEIGHT, LoopBench, _plans
from ml.household.benchmark.loop_report import SETS
from ml.household.benchmark.schedule import to_annotated
from ml.models.config import ActionLSTMConfig, AOGLSTMConfig
from ml.samples import AnnotatedSample, PlanSample
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm


def _students(
    bench: LoopBench,
    reviews: Sequence[AnnotatedSample],
    weights: Sequence[float],
    quick: bool,
) -> tuple[dict[str, Any], list[Any]]:
    """Teacher, its labels for the unreviewed pool, one student per weight: their scores."""
    domain, s = bench.domain, bench.schedule
    annotated = to_annotated(domain, bench.train) + [
        r for r in reviews for _ in range(REVIEW_WEIGHT)
    ]
    reviewed = {(r.sample_id, r.task) for r in reviews}
    pool = [p for p in bench.pool if (p.sample_id, p.task) not in reviewed]
    val = to_annotated(domain, bench.val)
    aog = train_aog_lstm(
        domain, annotated, val, AOGLSTMConfig(epochs=s.aog_epochs), seed=bench.seed
    ).model
    generated = generate_samples(aog, domain, pool)
    plans = [PlanSample(g.task, g.scene, g.plan, g.uncertainty) for g in generated]
    soft = with_next_actions(aog, domain, plans, 1.0)  # each student takes its share
    # The service's schedule (ActionLSTMConfig's defaults); --quick: the loop's quick one.
    schedule = dict(epochs=s.action_epochs, curriculum_k=s.curriculum_k) if quick else {}
    out: dict[str, Any] = {}
    for w in weights:
        config = ActionLSTMConfig(**schedule, distill=w)
        action = train_action_lstm(
            domain, _plans(domain, annotated), soft, bench.val, config, seed=bench.seed
        ).model
        out[str(w)] = bench.measure({"aog": aog, "action": action})
        bench.say(f"distill={w} ({len(reviews)} reviews): {_line(out[str(w)])}")
    return out, generated


def _line(m: dict[str, Any]) -> str:
    cells = [f"{name} {100 * m[name]['constrained']['accuracy']:.1f}"
             f"/{100 * m[name]['aog']['accuracy']:.1f}" for name in SETS]  # fmt: skip
    return ", ".join(cells) + " (constrained/aog)"


def run_distill_bench(
    seeds: Sequence[int],
    weights: Sequence[float] = (0.0, 0.5),
    *,
    reviews: int = 100,
    quick: bool = False,
    out: str | Path = "bench-distill",
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    schedule = QUICK if quick else FULL
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    domain = load_household()
    started = time.perf_counter()
    log(f"bench distill: seeds {list(seeds)}, weights {list(weights)}, reviews {reviews}")
    runs = []
    for seed in seeds:
        bench = LoopBench(domain, seed, schedule, log)
        bench.load()
        before, generated = _students(bench, (), weights, quick)
        # The simulated reviewer answers the most uncertain samples (the oracle's label).
        picked = generated[:reviews]  # generate_samples ranks most uncertain first
        answers = [
            AnnotatedSample(g.task, g.scene, bench.truth[(g.sample_id, g.task)], g.sample_id)
            for g in picked
        ]
        after, _ = _students(bench, answers, weights, quick)
        runs.append({"seed": seed, "before": before, "after": after})
    results = {
        "seeds": list(seeds),
        "weights": list(weights),
        "reviews": reviews,
        "schedule": asdict(schedule),
        "quick": quick,
        "runs": runs,
        "wall_seconds": time.perf_counter() - started,
        "load_average": os.getloadavg(),
    }
    (out / "distill.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    (out / "distill.md").write_text(report(results), encoding="utf-8")
    return results


def report(results: dict[str, Any]) -> str:
    """One row per (round, weight): the student's and the teacher's accuracy per set, means
    over seeds, and the student's gap to the teacher on the shifted sets."""
    runs = results["runs"]
    names = ("val", *SETS)
    head = "| round | distill | " + " | ".join(names) + " | gap on shifted (seen / unseen) |"
    lines = [
        f"Seeds {results['seeds']}; means over seeds. Cells: Action-LSTM `constrained` / "
        "AOG-LSTM `aog` sequence accuracy %. Gap: constrained - aog, points.",
        "",
        head,
        "|" + "---|" * (len(names) + 3),
    ]
    for round_ in ("before", "after"):
        label = "before" if round_ == "before" else f"after {results['reviews']} reviews"
        for w in results["weights"]:

            def acc(name: str, decoder: str, round_=round_, w=w) -> float:
                cells = [r[round_][str(w)][name][decoder] for r in runs]
                values = [c if name == "val" else c["accuracy"] for c in cells]
                return 100 * sum(values) / len(values)

            cells = [f"{acc(n, 'constrained'):.1f} / {acc(n, 'aog'):.1f}" for n in names]
            gaps = [acc(n, "constrained") - acc(n, "aog") for n in SETS[2:]]
            gap = " / ".join(f"{g:+.1f}" for g in gaps)
            lines.append(f"| {label} | {w} | " + " | ".join(cells) + f" | {gap} |")
    return "\n".join(lines) + "\n"
