"""The review queue's order: which generated samples a reviewer should see first, and why.

Ranking by the AOG-LSTM's uncertainty alone misses its confident mistakes: a scene unlike
any annotation (e.g. a task's object in a state no annotation of that task shows) is often
labeled wrong *and* with confidence. So each generated sample gets three signals, each with
a reason a reviewer can read, and a combined priority:

- `uncertainty`: the mean entropy of its or-node distributions (the paper's ranking);
- `disagreement`: others read the scene otherwise than the teacher's parse: the student (the
  Action-LSTM, decoded through the AOG) plans it otherwise (1; the reason names the first
  step where they differ), plus the fraction of a committee of AOG-LSTMs trained on
  bootstrap resamples of the annotations whose parse differs (0..1). The committee catches
  what one model's entropy cannot: a scene where models that saw slightly different
  annotations would each be confident, but of different things;
- `coverage`: the scene holds a fact no annotation of that task holds. Facts are read from
  the domain's vocabulary and the task's AOG, nothing else: for each scene class the task's
  AOG names (as a leaf's object), "absent", or "present with attribute = value"; and every
  pair of such facts (a combination). A new single fact scores 1, a new combination only
  0.5. A task nobody annotated is compared with the annotations of every task.
- `priority` (the default order) = disagreement + coverage + uncertainty / the pool's
  largest uncertainty, so a sample that is both novel and disputed comes first and
  uncertainty breaks ties. (On the household benchmark, seed 0: of 54 wrong labels among
  2,600, the first 100 by uncertainty hold 13, by priority 21; docs/benchmark.md.)

`random` is a seeded shuffle (the baseline a ranking must beat). Everything here is pure
Python over the domain objects: the service stores the scores when samples are generated,
so listing the queue is one indexed query.

    coverage = Coverage.of(domain, [(task, scene) for each annotation])
    scores = score_samples(domain, generated, coverage, student_plans=plans)
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from ml.domain.aog import AtomicAction
from ml.domain.domain import Domain
from ml.domain.scene import Scene
from ml.samples import GeneratedSample

RANKINGS = ("priority", "uncertainty", "disagreement", "coverage", "random")
DEFAULT_RANKING = "priority"

# A fact: (class, None) absent, or (class, attribute, value) present in that state; a class
# without attributes present is (class, "", "").
Fact = tuple[str, ...]

NEW_FACT = 1.0
NEW_COMBINATION = 0.5


def relevant_classes(domain: Domain, task: str) -> tuple[str, ...]:
    """The scene classes the task's AOG acts on (objects of its leaves), in vocabulary order."""
    named = {leaf.object for leaf in domain.task(task).aog.leaves()}
    return tuple(c for c in domain.vocabulary.class_names if c in named)


def scene_facts(domain: Domain, task: str, scene: Scene) -> tuple[Fact, ...]:
    """What the scene says about the classes the task acts on."""
    facts: list[Fact] = []
    for cls in relevant_classes(domain, task):
        obj = scene.get(cls)
        if obj is None:
            facts.append((cls, "absent"))
            continue
        specs = domain.vocabulary.attributes_of(cls)
        if not specs:
            facts.append((cls, "", ""))
        for spec in specs:
            facts.append((cls, spec.name, obj.attributes.get(spec.name, spec.default)))
    return tuple(facts)


def describe(fact: Fact) -> str:
    if fact[1] == "absent":
        return f"no {fact[0]}"
    if fact[1] == "":
        return f"a {fact[0]}"
    return f"a {fact[0]} with {fact[1]} {fact[2]}"


@dataclass
class Coverage:
    """The facts and fact pairs the annotations of each task hold."""

    singles: dict[str, set[Fact]] = field(default_factory=dict)
    pairs: dict[str, set[tuple[Fact, Fact]]] = field(default_factory=dict)
    # Every task's annotations together: what a task without annotations is compared with.
    all_singles: set[Fact] = field(default_factory=set)
    all_pairs: set[tuple[Fact, Fact]] = field(default_factory=set)

    @classmethod
    def of(cls, domain: Domain, annotated: Iterable[tuple[str, Scene]]) -> Coverage:
        coverage = cls()
        for task, scene in annotated:
            facts = scene_facts(domain, task, scene)
            pairs = set(itertools.combinations(facts, 2))
            coverage.singles.setdefault(task, set()).update(facts)
            coverage.pairs.setdefault(task, set()).update(pairs)
            coverage.all_singles.update(facts)
            coverage.all_pairs.update(pairs)
        return coverage

    def novelty(self, domain: Domain, task: str, scene: Scene) -> tuple[float, str | None]:
        """(score, reason): NEW_FACT for a fact no annotation of the task holds,
        NEW_COMBINATION for a new pair of known facts, 0 otherwise."""
        facts = scene_facts(domain, task, scene)
        own = task in self.singles
        singles = self.singles[task] if own else self.all_singles
        pairs = self.pairs[task] if own else self.all_pairs
        whose = f"of {task}" if own else "of any task"
        for fact in facts:
            if fact not in singles:
                return NEW_FACT, f"no annotation {whose} has {describe(fact)}"
        for a, b in itertools.combinations(facts, 2):
            if (a, b) not in pairs:
                return (
                    NEW_COMBINATION,
                    f"no annotation {whose} has {describe(a)} together with {describe(b)}",
                )
        return 0.0, None


@dataclass(frozen=True)
class SampleScores:
    uncertainty: float
    disagreement: float
    coverage: float
    priority: float
    reasons: tuple[str, ...]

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
    top = max((s.uncertainty for s in samples), default=0.0) or 1.0
    out = []
    for i, sample in enumerate(samples):
        reasons = []
        novelty, why = coverage.novelty(domain, sample.task, sample.scene)
        if why:
            reasons.append(why)
        disagreement = 0.0
        student = student_plans[i] if student_plans is not None else None
        if student is not None:
            why = disagreement_reason(sample.plan, student)
            if why:
                disagreement = 1.0
                reasons.append(why)
        if committee:
            others = sum(tuple(m[i]) != tuple(sample.choices) for m in committee)
            if others:
                disagreement += others / len(committee)
                reasons.append(
                    f"{others} of {len(committee)} AOG-LSTMs trained on resampled annotations "
                    "parse it otherwise"
                )
        reasons.append(f"uncertainty {sample.uncertainty:.2f} nats")
        out.append(
            SampleScores(
                uncertainty=float(sample.uncertainty),
                disagreement=disagreement,
                coverage=novelty,
                priority=disagreement + novelty + float(sample.uncertainty) / top,
                reasons=tuple(reasons),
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
