"""Distillation targets: the teacher's distribution over the next atomic action along a plan.

The AOG-LSTM (the teacher) gives a distribution over branches at every or-node; the
Action-LSTM (the student) predicts one atomic action at a time. Between the two sits the
parse trie of the task's AOG: every complete parse has a probability under the teacher (the
product of its branch probabilities), and at every prefix of a plan the teacher's
distribution over the next atomic action (or stop) is the mass of the parses that continue
the prefix with that action, renormalised over the parses that hold the prefix. Its argmax
is, in general, the teacher's greedy label; the rest of it says how close the alternatives
came (the other water source, the infeasible reading), which a hard label throws away.

    targets = next_action_targets(aog_model, domain, plan_samples)
    targets[i][t]  # ((atomic action text, probability), ...) at step t; "" is stop

A task with more than `max_parses` parses gets no targets (None: its samples keep their hard
labels); enumerating them would cost more than the samples are worth.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import torch

from ml.domain.aog import AtomicAction
from ml.encode.parses import encode_batch
from ml.samples import PlanSample
from ml.train.context import eval_mode, torch_threads

STOP = ""  # the key of "the plan ends here" in a step's distribution
MAX_PARSES = 1024

StepTargets = tuple[tuple[str, float], ...]


@torch.inference_mode()
def parse_log_probs(
    model: Any, tasks: Sequence[str], scenes: Sequence[Any], choices: Sequence[Sequence[int]]
) -> torch.Tensor:
    """(B,) the teacher's log-probability of each complete parse (tasks[i], choices[i]) in
    scenes[i], stepping its or-nodes as generation does (model.begin / model.step)."""
    batch, _ = encode_batch(model.codec, tasks, scenes, choices)
    ctx = model.begin(batch)
    width = batch.states.shape[1]
    total = torch.zeros(len(tasks))
    targets = torch.full((len(tasks), width), -1, dtype=torch.long)
    for i, c in enumerate(choices):
        targets[i, : len(c)] = torch.tensor(list(c), dtype=torch.long)
    for t in range(width):
        log_p = model.step(ctx, batch.states[:, t]).log_softmax(-1)  # (B, n_b)
        picked = log_p.gather(1, targets[:, t].clamp(min=0)[:, None])[:, 0]
        total += torch.where(targets[:, t] >= 0, picked, torch.zeros_like(picked))
    return total


def _step_targets(
    parses: list[tuple[tuple[AtomicAction, ...], float]], plan: tuple[AtomicAction, ...]
) -> tuple[StepTargets, ...]:
    """The next-action distribution at every prefix of `plan` (len(plan) + 1 steps), from the
    parses' probabilities; a prefix no parse holds (not a plan of the grammar) gets the plan's
    own next action with probability 1."""
    out = []
    for t in range(len(plan) + 1):
        mass: dict[str, float] = defaultdict(float)
        for parse_plan, p in parses:
            if parse_plan[:t] == plan[:t]:
                key = str(parse_plan[t]) if t < len(parse_plan) else STOP
                mass[key] += p
        total = sum(mass.values())
        if total <= 0:
            own = str(plan[t]) if t < len(plan) else STOP
            out.append(((own, 1.0),))
            continue
        out.append(tuple(sorted((k, v / total) for k, v in mass.items())))
    return tuple(out)


def next_action_targets(
    model: Any,
    domain: Any,
    samples: Sequence[PlanSample],
    *,
    batch_size: int = 4096,
    max_parses: int = MAX_PARSES,
    threads: int = 1,
) -> list[tuple[StepTargets, ...] | None]:
    """Per sample, the teacher's next-action distribution at every step of its plan (see the
    module docstring); None for a sample whose task has more than `max_parses` parses."""
    parses_of: dict[str, list[tuple[list[int], tuple[AtomicAction, ...]]]] = {}
    for task in {s.task for s in samples}:
        aog = domain.task(task).aog
        choices = aog.parses()
        if len(choices) <= max_parses:
            parses_of[task] = list(zip(choices, aog.parse_plans(), strict=True))
    # Every (sample, parse) pair, scored in batches.
    pairs = [(i, k) for i, s in enumerate(samples) for k in range(len(parses_of.get(s.task, ())))]
    scores = torch.empty(len(pairs))
    with torch_threads(threads), eval_mode(model):
        for start in range(0, len(pairs), batch_size):
            chunk = pairs[start : start + batch_size]
            tasks = [samples[i].task for i, _ in chunk]
            scores[start : start + len(chunk)] = parse_log_probs(
                model,
                tasks,
                [samples[i].scene for i, _ in chunk],
                [parses_of[t][k][0] for t, (_, k) in zip(tasks, chunk, strict=True)],
            )
    probs: dict[int, list[tuple[tuple[AtomicAction, ...], float]]] = defaultdict(list)
    for (i, k), score in zip(pairs, scores.exp().tolist(), strict=True):
        probs[i].append((parses_of[samples[i].task][k][1], score))
    return [
        _step_targets(probs[i], tuple(s.plan)) if s.task in parses_of else None
        for i, s in enumerate(samples)
    ]


def with_next_actions(
    teacher: Any, domain: Any, plans: Sequence[PlanSample], distill: float
) -> list[PlanSample]:
    """`plans` carrying the teacher's next-action distributions when `distill` > 0 (what
    ActionLSTMConfig.distill then trains towards); unchanged, and nothing computed, at 0."""
    if distill <= 0 or not plans:
        return list(plans)
    targets = next_action_targets(teacher, domain, plans)
    return [replace(p, next_actions=t) for p, t in zip(plans, targets, strict=True)]
