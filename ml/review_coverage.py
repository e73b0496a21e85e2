"""What the annotations cover: the facts, fact pairs and or-node decisions they show.

A confident mistake of the AOG-LSTM is most often a scene unlike what the annotations of its
task show. Two views of "unlike", both read from the domain's vocabulary and the task's AOG
only (nothing about any one domain):

- facts: for each scene class the task's AOG names (as a leaf's object), "absent", or
  "present with attribute = value"; a fact (or a pair of facts) no annotation of the task
  holds. The strongest case: the generated plan *uses* an object in a state no annotation of
  the task shows it in (e.g. pours into a bowl that is already full);
- decisions: each or-node the parse visits decides from the states of the objects its
  subtree acts on (its context). A context no annotation shows at that or-node is a decision
  the annotations never made, and the AOG-LSTM's choice there is a guess, however confident.
  Or-nodes are matched across tasks by their label and the leaves of their branches, so a
  task nobody annotated is compared with the tasks that share its sub-graphs.

    coverage = Coverage.of(domain, [(task, scene, choices) for each annotation])
    coverage.new_facts(domain, task, scene)       # facts no annotation of the task holds
    coverage.new_decisions(domain, task, scene, choices)
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from ml.domain.aog import AOG
from ml.domain.domain import Domain
from ml.domain.scene import Scene

# A fact: (class, "absent"), or (class, attribute, value) present in that state; a class
# without attributes present is (class, "", "").
Fact = tuple[str, ...]
# An or-node as the annotations of any task can share it: its label and its branches' leaves.
DecisionKey = tuple[str, tuple[tuple[str, ...], ...]]


def _classes_named(domain: Domain, named: set[str]) -> tuple[str, ...]:
    return tuple(c for c in domain.vocabulary.class_names if c in named)


def relevant_classes(domain: Domain, task: str) -> tuple[str, ...]:
    """The scene classes the task's AOG acts on (objects of its leaves), in vocabulary order."""
    return _classes_named(domain, {leaf.object for leaf in domain.task(task).aog.leaves()})


def facts_of(domain: Domain, classes: Sequence[str], scene: Scene) -> tuple[Fact, ...]:
    """What the scene says about `classes`."""
    facts: list[Fact] = []
    for cls in classes:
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


def scene_facts(domain: Domain, task: str, scene: Scene) -> tuple[Fact, ...]:
    """What the scene says about the classes the task acts on."""
    return facts_of(domain, relevant_classes(domain, task), scene)


def describe(fact: Fact) -> str:
    if fact[1] == "absent":
        return f"no {fact[0]}"
    if fact[1] == "":
        return f"a {fact[0]}"
    return f"a {fact[0]} with {fact[1]} {fact[2]}"


@dataclass(frozen=True)
class Decision:
    """One or-node of a parse: what it is, what it decided from, and what it chose."""

    key: DecisionKey
    label: str
    facts: tuple[Fact, ...]  # the states of the objects its subtree acts on
    branch: int
    position: int  # its index in the parse's choices (and distributions)


def decision_key(aog: AOG, or_node: int) -> DecisionKey:
    branches = aog.nodes[or_node].children
    return (
        aog.or_node_label(or_node),
        tuple(tuple(str(a) for a in aog.leaves_under(b)) for b in branches),
    )


def decisions(domain: Domain, task: str, scene: Scene, choices: Sequence[int]) -> list[Decision]:
    """The or-node decisions of a parse, in parse order."""
    aog = domain.task(task).aog
    out = []
    for position, (node, branch) in enumerate(
        zip(aog.walk(choices).or_nodes, choices, strict=True)
    ):
        classes = _classes_named(domain, {leaf.object for leaf in aog.leaves_under(node)})
        out.append(
            Decision(
                decision_key(aog, node),
                aog.or_node_label(node),
                facts_of(domain, classes, scene),
                int(branch),
                position,
            )
        )
    return out


@dataclass
class Coverage:
    """The facts, fact pairs and decision contexts the annotations of each task hold."""

    singles: dict[str, set[Fact]] = field(default_factory=dict)
    pairs: dict[str, set[tuple[Fact, Fact]]] = field(default_factory=dict)
    # Every task's annotations together: what a task without annotations is compared with.
    all_singles: set[Fact] = field(default_factory=set)
    all_pairs: set[tuple[Fact, Fact]] = field(default_factory=set)
    contexts: dict[tuple[str, DecisionKey], set[tuple[Fact, ...]]] = field(default_factory=dict)
    all_contexts: dict[DecisionKey, set[tuple[Fact, ...]]] = field(default_factory=dict)

    @classmethod
    def of(cls, domain: Domain, annotated: Iterable[tuple[str, Scene, Sequence[int]]]) -> Coverage:
        coverage = cls()
        for task, scene, choices in annotated:
            facts = scene_facts(domain, task, scene)
            pairs = set(itertools.combinations(facts, 2))
            coverage.singles.setdefault(task, set()).update(facts)
            coverage.pairs.setdefault(task, set()).update(pairs)
            coverage.all_singles.update(facts)
            coverage.all_pairs.update(pairs)
            for d in decisions(domain, task, scene, choices):
                coverage.contexts.setdefault((task, d.key), set()).add(d.facts)
                coverage.all_contexts.setdefault(d.key, set()).add(d.facts)
        return coverage

    def _whose(self, task: str) -> str:
        return f"of {task}" if task in self.singles else "of any task"

    def new_facts(self, domain: Domain, task: str, scene: Scene) -> list[Fact]:
        """The scene's facts that no annotation of the task holds (of any task, for a task
        nobody annotated)."""
        known = self.singles.get(task, self.all_singles)
        return [f for f in scene_facts(domain, task, scene) if f not in known]

    def new_pair(self, domain: Domain, task: str, scene: Scene) -> tuple[Fact, Fact] | None:
        """The first pair of the scene's facts that no annotation of the task holds together."""
        known = self.pairs.get(task, self.all_pairs)
        for pair in itertools.combinations(scene_facts(domain, task, scene), 2):
            if pair not in known:
                return pair
        return None

    def new_decisions(
        self, domain: Domain, task: str, scene: Scene, choices: Sequence[int]
    ) -> list[tuple[Decision, str]]:
        """The parse's decisions whose context no annotation shows at that or-node (of the
        task; of any task where the task's annotations never reach it), each with a reason."""
        out = []
        for d in decisions(domain, task, scene, choices):
            seen = self.contexts.get((task, d.key))
            whose = f"of {task}"
            if seen is None:
                seen, whose = self.all_contexts.get(d.key, set()), "of any task"
            if d.facts in seen:
                continue
            if not seen:
                out.append((d, f"no annotation {whose} decides {d.label}"))
                continue
            facts = set(d.facts)
            nearest = min(seen, key=lambda c: (len(facts.symmetric_difference(c)), c))
            differ = [describe(f) for f in d.facts if f not in nearest]
            out.append(
                (
                    d,
                    f"no annotation {whose} decides {d.label} in this state (the nearest "
                    f"differs in: {', '.join(differ)})",
                )
            )
        return out
