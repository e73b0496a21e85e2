"""`aogplan bench loop`: the teaching loop measured on the household benchmark.

For each seed: the pipeline on the 215 annotations (AOG-LSTM, generation on the pool,
Action-LSTM with the curriculum), scored before any review on test, test_unseen and a
shifted test set (ml.household.dataset.shifted_test: other agent positions and box sizes,
the same rules). Then the review queue is ranked by each ranking of ml.review_ranking (the
signals computed as the service computes them: coverage of the annotations, the Action-LSTM's
plans, a committee of AOG-LSTMs from other seeds); a simulated reviewer that always knows the answer
(the household oracle) reviews the first k samples: each becomes an annotation (accepted if
the generated label was right, corrected otherwise) weighing REVIEW_WEIGHT; the pipeline runs
again on the rest of the pool, and everything is scored again.

Reported per ranking and k: sequence accuracy of the Action-LSTM (constrained), of the
AOG-LSTM's parse (aog), and of what `decoder: "auto"` serves (the better on val), on each set;
feasibility errors (a feasible plan for an infeasible scene or the other way round); the
recall of the pool's wrong generated labels within the first k; the calibration of the
AOG-LSTM's or-node probabilities on test (ECE, reliability bins; teacher-forced).

    aogplan bench loop [--quick] [--seeds 0,1] [--k 50,100] [--out DIR]
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch

from ml.distill import with_next_actions
from ml.domain.aog import TASK_FAIL_ACTION
from ml.encode.parses import encode_batch
from ml.generate import generate_samples
from ml.household import load_household
from ml.household.benchmark.loop_report import RANKINGS, SETS, plot, report
from ml.household.benchmark.schedule import subset, to_annotated
from ml.household.dataset import build_samples, shifted_test
from ml.household.oracle import annotate
from ml.models.config import ActionLSTMConfig, AOGLSTMConfig
from ml.planner import Planner
from ml.review_committee import committee_parses
from ml.review_coverage import Coverage
from ml.review_ranking import rank, score_samples
from ml.samples import AnnotatedSample, PlanSample, PoolItem
from ml.train.action_lstm import train_action_lstm
from ml.train.aog_lstm import train_aog_lstm

# What the service's training data does with a reviewed sample (app/jobs/data.py).
REVIEW_WEIGHT = 3


@dataclass(frozen=True)
class LoopSchedule:
    aog_epochs: int
    action_epochs: int
    curriculum_k: int
    committee: int
    pool: int | None  # pool items used (None: all 2,600)
    shifted_per_task: int
    test_limit: int | None = None


# The Action-LSTM's 30 epochs of the service are cut to 15 (the curriculum still admits every
# sample by epoch 12): seven trainings per seed must fit a loaded 2-core machine.
FULL = LoopSchedule(
    aog_epochs=150, action_epochs=15, curriculum_k=3, committee=2, pool=None, shifted_per_task=60
)
QUICK = LoopSchedule(
    aog_epochs=30,
    action_epochs=4,
    curriculum_k=1,
    committee=2,
    pool=520,
    shifted_per_task=10,
    test_limit=240,
)


def _subset(samples: Sequence[Any], n: int | None) -> list[Any]:
    """The first n, round-robin over tasks (every task keeps its share); all when None."""
    return list(samples) if n is None else subset(samples, n)


def _plans(domain: Any, annotated: Sequence[AnnotatedSample]) -> list[PlanSample]:
    return [
        PlanSample(a.task, a.scene, tuple(domain.task(a.task).aog.plan(a.choices)))
        for a in annotated
    ]


def expected_calibration_error(
    model: Any, samples: Sequence[AnnotatedSample], bins: int = 10
) -> dict[str, Any]:
    """ECE of the AOG-LSTM's or-node probabilities (teacher-forced along the annotated parse):
    per or-node, confidence = the top branch's probability, correct = it is the annotated one."""
    was_training = model.training
    model.eval()
    with torch.inference_mode():
        batch, targets = encode_batch(
            model.codec, [s.task for s in samples], [s.scene for s in samples],
            [s.choices for s in samples],
        )  # fmt: skip
        logits, _ = model(batch, targets)
    model.train(was_training)
    probs = logits.softmax(-1)  # (B, T, n_b)
    conf, guess = probs.max(-1)
    mask = batch.mask
    conf, correct = conf[mask], (guess == targets)[mask].float()
    edges = torch.linspace(0, 1, bins + 1)
    table, ece = [], 0.0
    for b in range(bins):
        inside = (conf > edges[b]) & (conf <= edges[b + 1])
        n = int(inside.sum())
        if n:
            c, a = float(conf[inside].mean()), float(correct[inside].mean())
            ece += n / len(conf) * abs(c - a)
            table.append({"bin": [float(edges[b]), float(edges[b + 1])], "n": n, "conf": c,
                          "acc": a})  # fmt: skip
    return {"ece": ece, "or_nodes": int(len(conf)), "bins": table}


class LoopBench:
    def __init__(self, domain: Any, seed: int, schedule: LoopSchedule, log: Callable) -> None:
        self.domain, self.seed, self.schedule, self.log = domain, seed, schedule, log
        self.started = time.perf_counter()

    def say(self, text: str) -> None:
        self.log(f"[seed {self.seed} {time.perf_counter() - self.started:7.1f}s] {text}")

    # -- data ------------------------------------------------------------------------------

    def load(self) -> None:
        s = self.schedule
        rows = build_samples(self.seed, domain=self.domain)
        self.train = [r.plan_sample() for r in rows["train"]]
        self.val = [r.plan_sample() for r in rows["val"]]
        self.sets = {
            "test": _subset([r.plan_sample() for r in rows["test"]], s.test_limit),
            "test_unseen": [r.plan_sample() for r in rows["test_unseen"]],
        }
        shifted = [r.plan_sample() for r in shifted_test(s.shifted_per_task, self.seed)]
        self.sets["shifted_seen"] = [p for p in shifted if self.domain.task(p.task).seen]
        self.sets["shifted_unseen"] = [p for p in shifted if not self.domain.task(p.task).seen]
        self.pool = _subset([r.pool_item() for r in rows["pool"]], s.pool)
        # The oracle's label of every pool pair: what the simulated reviewer answers.
        self.truth = {
            (p.sample_id, p.task): tuple(annotate(self.domain.task(p.task), p.scene).choices)
            for p in self.pool
        }

    # -- one run of the pipeline -------------------------------------------------------------

    def pipeline(self, reviews: Sequence[AnnotatedSample], pool: Sequence[PoolItem]) -> dict:
        s = self.schedule
        annotated = to_annotated(self.domain, self.train) + [
            r for r in reviews for _ in range(REVIEW_WEIGHT)
        ]
        val = to_annotated(self.domain, self.val)
        aog = train_aog_lstm(
            self.domain, annotated, val, AOGLSTMConfig(epochs=s.aog_epochs), seed=self.seed
        ).model
        generated = generate_samples(aog, self.domain, list(pool))
        plans = [PlanSample(g.task, g.scene, g.plan, g.uncertainty) for g in generated]
        config = ActionLSTMConfig(epochs=s.action_epochs, curriculum_k=s.curriculum_k)
        # As the service trains it: towards the teacher's distributions (config.distill).
        plans = with_next_actions(aog, self.domain, plans, config.training.distill)
        action = train_action_lstm(
            self.domain, _plans(self.domain, annotated), plans, self.val, config, seed=self.seed
        ).model
        return {"aog": aog, "action": action, "generated": generated, "annotated": annotated}

    def measure(self, run: dict) -> dict[str, Any]:
        planner = Planner(self.domain, action_model=run["action"], aog_model=run["aog"])
        out: dict[str, Any] = {}
        val_acc = {}
        for decoder in ("constrained", "aog"):
            plans = planner.plan_batch([(p.task, p.scene) for p in self.val], decoder)
            val_acc[decoder] = sum(
                tuple(r.plan) == tuple(p.plan) for r, p in zip(plans, self.val, strict=True)
            ) / len(self.val)
        auto = "aog" if val_acc["aog"] > val_acc["constrained"] else "constrained"
        out["val"] = val_acc
        out["auto"] = auto
        for name, samples in self.sets.items():
            entry = {}
            for decoder in ("constrained", "aog"):
                results = planner.plan_batch([(p.task, p.scene) for p in samples], decoder)
                right = feas_err = 0
                for r, p in zip(results, samples, strict=True):
                    right += tuple(r.plan) == tuple(p.plan)
                    feas_err += (not r.feasible) != (tuple(p.plan) == (TASK_FAIL_ACTION,))
                entry[decoder] = {
                    "accuracy": right / len(samples),
                    "feasibility_errors": feas_err,
                    "n": len(samples),
                }
            entry["auto"] = entry[auto]
            out[name] = entry
        out["calibration"] = expected_calibration_error(
            run["aog"], to_annotated(self.domain, self.sets["test"])
        )
        return out

    # -- the queue ---------------------------------------------------------------------------

    def queue_scores(self, run: dict) -> list[Any]:
        generated = run["generated"]
        annotated = run["annotated"]
        coverage = Coverage.of(self.domain, [(a.task, a.scene, a.choices) for a in annotated])
        planner = Planner(self.domain, action_model=run["action"])
        student = [r.plan for r in planner.plan_batch([(g.task, g.scene) for g in generated])]
        committee = committee_parses(
            self.domain,
            annotated,
            to_annotated(self.domain, self.val),
            AOGLSTMConfig(epochs=self.schedule.aog_epochs),
            generated,
            self.schedule.committee,
            self.seed,
        )
        return score_samples(self.domain, generated, coverage, student, committee)

    def run(self, ks: Sequence[int], retrain: Sequence[str] = RANKINGS) -> dict[str, Any]:
        """Recall for every ranking; reviews and a retraining for those in `retrain`."""
        self.load()
        self.say(f"data: {len(self.pool)} pool pairs, " + ", ".join(
            f"{k} {len(v)}" for k, v in self.sets.items()))  # fmt: skip
        base = self.pipeline([], self.pool)
        before = self.measure(base)
        self.say(f"before: {_line(before)}")
        generated = base["generated"]
        wrong = [tuple(g.choices) != self.truth[(g.sample_id, g.task)] for g in generated]
        scores = self.queue_scores(base)
        self.say(f"queue scored ({sum(wrong)} wrong generated labels of {len(wrong)})")
        result: dict[str, Any] = {
            "seed": self.seed,
            "wrong_labels": sum(wrong),
            "generated": len(wrong),
            "before": before,
            "recall": {},
            "after": {},
        }
        for ranking in RANKINGS:
            order = rank(scores, ranking, seed=self.seed)
            result["recall"][ranking] = {
                str(k): sum(wrong[i] for i in order[:k]) / max(sum(wrong), 1)
                for k in (25, 50, 100, 200)
            }
            for k in ks if ranking in retrain else ():
                picked = set(order[:k])
                reviews = [
                    AnnotatedSample(g.task, g.scene, self.truth[(g.sample_id, g.task)])
                    for i, g in enumerate(generated)
                    if i in picked
                ]
                reviewed_ids = {(generated[i].sample_id, generated[i].task) for i in picked}
                rest = [p for p in self.pool if (p.sample_id, p.task) not in reviewed_ids]
                after = self.measure(self.pipeline(reviews, rest))
                result["after"].setdefault(ranking, {})[str(k)] = after
                self.say(f"{ranking} k={k}: {_line(after)}")
        return result


def _line(m: dict[str, Any]) -> str:
    return (
        ", ".join(
            f"{name} {100 * m[name]['constrained']['accuracy']:.1f}"
            f"/{100 * m[name]['aog']['accuracy']:.1f}"
            for name in SETS
        )
        + f" (constrained/aog; auto={m['auto']}; ECE {m['calibration']['ece']:.3f})"
    )


def run_loop_bench(
    seeds: Sequence[int],
    ks: Sequence[int],
    *,
    quick: bool = False,
    rankings: Sequence[str] = RANKINGS,
    out: str | Path = "bench-loop",
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """The loop for each seed; `rankings`: those whose first k are reviewed and retrained on
    (every ranking's recall is reported). The results are written after each seed, so a run
    cut short keeps the seeds it finished."""
    unknown = [r for r in rankings if r not in RANKINGS]
    if unknown:
        raise ValueError(f"unknown rankings {unknown}; allowed: {', '.join(RANKINGS)}")
    schedule = QUICK if quick else FULL
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    domain = load_household()
    started = time.perf_counter()
    log(
        f"bench loop: seeds {list(seeds)}, k {list(ks)}, rankings {list(rankings)}, "
        f"schedule {asdict(schedule)}"
    )
    results: dict[str, Any] = {
        "seeds": list(seeds),
        "k": list(ks),
        "rankings": list(rankings),
        "schedule": asdict(schedule),
        "quick": quick,
        "runs": [],
    }
    for seed in seeds:
        results["runs"].append(LoopBench(domain, seed, schedule, log).run(ks, rankings))
        results["wall_seconds"] = time.perf_counter() - started
        results["load_average"] = os.getloadavg()
        (out / "loop.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
        (out / "loop.md").write_text(report(results), encoding="utf-8")
    plot(results, out)
    return results
