"""The review queue's order: which generated samples a reviewer should see first, and why.

Ranking by the AOG-LSTM's uncertainty alone misses its confident mistakes: a scene unlike
any annotation is often labeled wrong *and* with confidence. So each generated sample gets
signals, each with a reason a reviewer can read, and a combined priority:

- `uncertainty`: the mean entropy of its or-node distributions (the paper's ranking);
- `disagreement`: others read the scene otherwise than the teacher's parse: the fraction of
  a committee of AOG-LSTMs (the served kind, trained on the same annotations from other
  seeds) whose parse differs (0..1), plus 1 where the student (the Action-LSTM, decoded
  through the AOG) plans it otherwise (the reason names the first step where they differ).
  Members that saw every annotation agree wherever the annotations decide; where they
  differ, the annotations left the choice open;
- `coverage` (ml.review_coverage): 1 where the plan uses an object in a state no annotation
  of the task shows; 0.5 for another fact, or pair of facts, no annotation of the task holds;
- `novelty`: the largest doubt (1 - the probability of the chosen branch) at an or-node whose
  context (its objects' states) no annotation shows at that or-node; 0 when every decision
  was annotated in that state.
- `priority` (the default order) = the committee's fraction + (1 where the plan uses an
  object in a new state) + novelty + DOUBT_WEIGHT * the largest doubt at any or-node. The
  student's disagreement is left out of it: it adds the student's own mistakes, not the
  teacher's. (Household benchmark, seeds 0-2: of the wrong generated labels, the first 100
  by priority hold most, by uncertainty a quarter; docs/benchmark.md, "The teaching loop".)

`random` is a seeded shuffle (the baseline a ranking must beat). Everything here is pure
Python over the domain objects: the service stores the scores when samples are generated,
so listing the queue is one indexed query.

    coverage = Coverage.of(domain, [(task, scene, choices) for each annotation])
    scores = score_samples(domain, generated, coverage, student_plans=plans, committee=parses)
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from dataclasses import dataclass

from ml.domain.aog import AtomicAction
from ml.domain.domain import Domain
from ml.review_coverage import Coverage, describe
from ml.samples import GeneratedSample

RANKINGS = ("priority", "uncertainty", "disagreement", "coverage", "random")
DEFAULT_RANKING = "priority"

NEW_FACT_USED = 1.0
NEW_FACT = 0.5
# A new decision counts at least this, so that one the AOG-LSTM is sure of still comes before
# an annotated one.
NOVELTY_FLOOR = 1e-3
# How much the plain doubt (no novelty) counts: a tie-break among the rest, mostly.
DOUBT_WEIGHT = 0.1


@dataclass(frozen=True)
class SampleScores:
    uncertainty: float
    disagreement: float
    coverage: float
    priority: float
    reasons: tuple[str, ...]
    novelty: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in RANKINGS if name != "random"}


def _plan_text(plan: Sequence[AtomicAction]) -> str:
    return ", ".join(str(step) for step in plan)


def disagreement_reason(
    teacher: Sequence[AtomicAction], student: Sequence[AtomicAction]
) -> str | None:
    """Where the student's plan leaves the teacher's, in words; None when they agree."""
    if tuple(teacher) == tuple(student):
        return None
    for t, (a, b) in enumerate(zip(teacher, student, strict=False)):
        if a != b:
            return f"the Action-LSTM plans {b} at step {t + 1} where the parse has {a}"
    longer, shorter = (teacher, student) if len(teacher) > len(student) else (student, teacher)
    who = "the parse" if longer is teacher else "the Action-LSTM"
    return f"{who} goes on after step {len(shorter)} with {longer[len(shorter)]}"


def doubts(sample: GeneratedSample) -> list[float]:
    """1 - the probability of the chosen branch, per or-node of the parse (none without
    distributions)."""
    return [
        1.0 - float(dist[choice])
        for dist, choice in zip(sample.distributions, sample.choices, strict=False)
    ]


def _coverage(
    domain: Domain, coverage: Coverage, sample: GeneratedSample
) -> tuple[float, float, str | None]:
    """(coverage, whether the plan uses an object in a new state, reason)."""
    new = coverage.new_facts(domain, sample.task, sample.scene)
    whose = f"of {sample.task}" if sample.task in coverage.singles else "of any task"
    used = {step.object for step in sample.plan}
    for fact in new:
        if fact[0] in used and fact[1] != "absent":
            why = f"the plan uses the {fact[0]}, but no annotation {whose} has {describe(fact)}"
            return NEW_FACT_USED, 1.0, why
    if new:
        return NEW_FACT, 0.0, f"no annotation {whose} has {describe(new[0])}"
    pair = coverage.new_pair(domain, sample.task, sample.scene)
    if pair is not None:
        a, b = pair
        return NEW_FACT, 0.0, f"no annotation {whose} has {describe(a)} together with {describe(b)}"
    return 0.0, 0.0, None


def score_samples(
    domain: Domain,
    samples: Sequence[GeneratedSample],
    coverage: Coverage,
    student_plans: Sequence[Sequence[AtomicAction] | None] | None = None,
    committee: Sequence[Sequence[Sequence[int]]] = (),
) -> list[SampleScores]:
    """The queue's signals for each sample (in the order given); `student_plans`: the
    Action-LSTM's plan for each sample's (task, scene), None where there is none;
    `committee`: per committee member, its parse (choices) of each sample."""
    if student_plans is not None and len(student_plans) != len(samples):
        raise ValueError(f"{len(samples)} samples but {len(student_plans)} student plans")
    for member in committee:
        if len(member) != len(samples):
            raise ValueError(f"{len(samples)} samples but a committee member parsed {len(member)}")
    out = []
    for i, sample in enumerate(samples):
        reasons = []
        covered, used, why = _coverage(domain, coverage, sample)
        if why:
            reasons.append(why)
        doubt = doubts(sample)
        novelty, why = 0.0, None
        # The reason names the new decision the AOG-LSTM was least sure of (the first of equals).
        for decision, said in coverage.new_decisions(
            domain, sample.task, sample.scene, sample.choices
        ):
            here = doubt[decision.position] if decision.position < len(doubt) else 0.0
            if here + NOVELTY_FLOOR > novelty:
                novelty, why = here + NOVELTY_FLOOR, said
        if why:
            reasons.append(why)
        disputed = 0.0
        if committee:
            others = sum(tuple(m[i]) != tuple(sample.choices) for m in committee)
            if others:
                disputed = others / len(committee)
                reasons.append(
                    f"{others} of {len(committee)} AOG-LSTMs trained on the same annotations "
                    "parse it otherwise"
                )
        disagreement = disputed
        student = student_plans[i] if student_plans is not None else None
        if student is not None:
            why = disagreement_reason(sample.plan, student)
            if why:
                disagreement += 1.0
                reasons.append(why)
        reasons.append(f"uncertainty {sample.uncertainty:.2f} nats")
        out.append(
            SampleScores(
                uncertainty=float(sample.uncertainty),
                disagreement=disagreement,
                coverage=covered,
                priority=disputed + used + novelty + DOUBT_WEIGHT * max(doubt, default=0.0),
                reasons=tuple(reasons),
                novelty=novelty,
            )
        )
    return out


def rank(scores: Sequence[SampleScores], ranking: str, seed: int = 0) -> list[int]:
    """Indices of `scores` in the queue's order for `ranking` (highest first; ties by index)."""
    if ranking not in RANKINGS:
        raise ValueError(f"unknown ranking {ranking!r}; allowed: {', '.join(RANKINGS)}")
    order = list(range(len(scores)))
    if ranking == "random":
        random.Random(seed).shuffle(order)
        return order
    return sorted(order, key=lambda i: (-getattr(scores[i], ranking), i))
