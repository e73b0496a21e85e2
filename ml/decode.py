"""Decoding atomic-action sequences from a step model: greedy (the paper) and AOG-constrained.

Every sequence model here (Action-LSTM, RNN, MLP, the joint ablation) exposes the same step
interface, so one decoder serves them all:

    state = model.begin(features)                      # features: the batch of (task, scene)
    scores, state = model.step(state, prev_action, prev_object, graph)
    # scores: (batch, n_actions * n_objects + 1) log-scores over atomic actions, the last = stop
    # graph: where the plan so far is followed by the prefix automaton, per atomic id (batch,
    # ids + 1) "context_object" (the object of the leaf before it in the task's graph) and
    # "allowed"; all-agent / all-True rows once a greedy plan left the grammar

The atomic action (a, o) has id `a * n_objects + o` over the vocabulary's action and object
tokens (task_fail included); `STOP` is the extra last column.

Constrained decoding precompiles each task's AOG into a prefix automaton: the trie of the plans
of all its parses, as a dense tensor `next_state[state, atomic_id]` (-1 where that atomic action
leaves the grammar) and `accepting[state]` (the prefix is a complete plan). At each step the
highest-scoring allowed atomic action is taken for every sample at once, and stop is allowed
only in accepting states, so the result is the plan of some parse by construction. The only
Python loop is over steps (at most the longest plan + 1), never over samples.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch

from ml.domain.aog import AtomicAction
from ml.encode.plans import AtomicIndex
from ml.models import SEQUENCE_DECODERS

# Up to this many plans, PrefixAutomaton.valid_ids walks the table in Python (measured: one
# plan 0.25 -> 0.02 ms); more go through tensor operations, one per step for all of them.
SMALL_BATCH = 16


class StepModel(Protocol):
    def begin(self, features: dict[str, torch.Tensor]) -> Any: ...

    def step(
        self,
        state: Any,
        prev_action: torch.Tensor,
        prev_object: torch.Tensor,
        graph: dict[str, torch.Tensor] | None = None,
    ) -> tuple[torch.Tensor, Any]: ...


class PrefixAutomaton:
    """Tries of every task's parse plans, merged into one state space with tensor tables.

    State 0 is a dead state (nothing allowed, not accepting) that padding rows can sit in.
    """

    def __init__(self, domain: Any, index: AtomicIndex) -> None:
        self.domain = domain
        self.index = index
        tasks = list(domain.tasks.values())
        self.task_names: tuple[str, ...] = tuple(t.name for t in tasks)
        n_ids = index.stop
        edges: list[dict[int, int]] = [{}]  # state 0: dead
        accepting: list[bool] = [False]
        roots: list[int] = []
        self.max_plan_len = 0
        # (state, atomic id) -> the object of the leaf before it in the graph's order.
        context: dict[tuple[int, int], int] = {}
        agent = len(index.object_tokens)
        for task in tasks:
            root = len(edges)
            edges.append({})
            accepting.append(False)
            roots.append(root)
            aog = task.aog
            previous = _previous_leaf_objects(aog, index.object_tokens, agent)
            for choices, plan in zip(aog.parses(), aog.parse_plans(), strict=True):
                self.max_plan_len = max(self.max_plan_len, len(plan))
                state = root
                for atomic, node in zip(plan, _parse_leaf_nodes(aog, choices), strict=True):
                    atomic_id = index.id_of(atomic)
                    context.setdefault((state, atomic_id), previous[node])
                    nxt = edges[state].get(atomic_id)
                    if nxt is None:
                        nxt = len(edges)
                        edges.append({})
                        accepting.append(False)
                        edges[state][atomic_id] = nxt
                    state = nxt
                accepting[state] = True
        table = torch.full((len(edges), n_ids), -1, dtype=torch.long)
        for state, out in enumerate(edges):
            for atomic_id, nxt in out.items():
                table[state, atomic_id] = nxt
        self.next_state = table  # (states, atomic ids)
        # context_object[state, id]: what the step would act after in the graph (the previous
        # leaf's object; `agent` = none), e.g. the source a pour_into(cup) pours from.
        self.context_object = torch.full((len(edges), n_ids + 1), agent, dtype=torch.long)
        for (state, atomic_id), obj in context.items():
            self.context_object[state, atomic_id] = obj
        self.accepting = torch.tensor(accepting, dtype=torch.bool)  # (states,)
        # allowed[state] over atomic ids + stop: the decoder's mask, precomputed once.
        self.allowed = torch.cat([table >= 0, self.accepting[:, None]], dim=1)
        self.roots = torch.tensor(roots, dtype=torch.long)  # (tasks,)
        self._accepting = accepting
        self._roots = roots
        self._rows: dict[int, list[int]] = {}

    @property
    def n_states(self) -> int:
        return self.next_state.shape[0]

    def root_states(self, tasks: Sequence[str]) -> torch.Tensor:
        return self.roots[self.domain.task_rows(tasks)]

    def next_actions(self, task: str, prefix: Sequence[AtomicAction]) -> set[AtomicAction | None]:
        """Same contract as AOG.next_actions (None = stop allowed); for tests and tools."""
        state = int(self.root_states([task])[0])
        for atomic in prefix:
            state = int(self.next_state[state, self.index.id_of(atomic)])
            if state < 0:
                return set()
        allowed = self.allowed[state]
        out: set[AtomicAction | None] = {
            self.index.atomic(i) for i in torch.nonzero(allowed[:-1]).flatten().tolist()
        }
        if bool(allowed[-1]):
            out.add(None)
        return out

    def valid_ids(
        self, tasks: Sequence[str], ids: torch.Tensor, lengths: torch.Tensor
    ) -> torch.Tensor:
        """(batch,) bool: whether each plan of atomic ids (batch, steps), its first
        `lengths` steps, is the plan of some parse; stepping every plan at once."""
        if len(tasks) <= SMALL_BATCH:
            return torch.tensor(self._valid_walk(tasks, ids.tolist(), lengths.tolist()))
        state = self.root_states(tasks)
        last = self.next_state.shape[1] - 1
        for t in range(ids.shape[1]):
            active = (lengths > t) & (state >= 0)
            nxt = self.next_state[state.clamp(min=0), ids[:, t].clamp(min=0, max=last)]
            state = torch.where(active, nxt, state)
        return (state >= 0) & self.accepting[state.clamp(min=0)]

    def _valid_walk(
        self, tasks: Sequence[str], ids: list[list[int]], lengths: list[int]
    ) -> list[bool]:
        """valid_ids by a walk over the table as lists: for a few plans, a few dozen list
        reads instead of a tensor operation per step."""
        rows = self._rows  # state -> its row of the table as a list, filled as states are met
        last = self.next_state.shape[1] - 1
        out = []
        for state, plan, n in zip(self.root_states(tasks).tolist(), ids, lengths, strict=True):
            for atomic_id in plan[:n]:
                row = rows.get(state)
                if row is None:
                    row = rows[state] = self.next_state[state].tolist()
                state = row[min(max(atomic_id, 0), last)]
                if state < 0:
                    break
            out.append(state >= 0 and self._accepting[state])
        return out

    def is_valid(self, tasks: Sequence[str], plans: Sequence[Sequence[AtomicAction]]) -> list[bool]:
        """Whether each plan is the plan of some parse of its task's AOG (a walk over the
        table's rows as lists, as `valid_ids` for a few plans)."""
        rows = self._rows
        out = []
        for row, plan in zip(self.domain.task_rows(tasks), plans, strict=True):
            state = self._roots[row]
            for atomic in plan:
                try:
                    atomic_id = self.index.id_of(atomic)
                except ValueError:
                    state = -1
                    break
                table_row = rows.get(state)
                if table_row is None:
                    table_row = rows[state] = self.next_state[state].tolist()
                state = table_row[atomic_id]
                if state < 0:
                    break
            out.append(state >= 0 and self._accepting[state])
        return out


def _parse_leaf_nodes(aog: Any, choices: Sequence[int]) -> list[int]:
    """The leaf nodes of a parse, in plan order (AOG.walk's traversal, by node)."""
    stack, k, out = [0], 0, []
    while stack:
        node = aog.nodes[stack.pop()]
        if node.atomic is not None:
            out.append(node.index)
        elif node.type == "or":
            stack.append(node.children[choices[k]])
            k += 1
        else:
            stack.extend(reversed(node.children))
    return out


def _previous_leaf_objects(aog: Any, objects: Sequence[str], none: int) -> dict[int, int]:
    """Leaf node -> the object of the leaf before it in pre-order (`none` for the first)."""
    out, last = {}, none
    for node in aog.nodes:
        if node.atomic is not None:
            out[node.index] = last
            last = objects.index(node.atomic.object)
    return out


@functools.lru_cache(maxsize=8)
def _compiled(domain_hash: str, domain: Any) -> tuple[AtomicIndex, PrefixAutomaton]:
    index = AtomicIndex.of(domain.vocabulary)
    return index, PrefixAutomaton(domain, index)


def compile_domain(domain: Any) -> tuple[AtomicIndex, PrefixAutomaton]:
    """The atomic index and prefix automaton of a domain, compiled once per domain hash."""
    return _compiled(domain.hash(), domain)


@dataclass
class Decoded:
    """A batch of decoded plans as tensors; `plans()` turns them into atomic actions."""

    atomic_ids: torch.Tensor  # (batch, steps) long, stop/padding = index.stop
    probs: torch.Tensor  # (batch, steps) float: p of each chosen step (see decode())
    lengths: torch.Tensor  # (batch,) long: steps before stop
    index: AtomicIndex

    def plans(self) -> list[list[tuple[AtomicAction, float]]]:
        table = self.index.table
        ids = self.atomic_ids.tolist()
        probs = self.probs.tolist()
        return [
            [(table[ids[b][t]], probs[b][t]) for t in range(n)]
            for b, n in enumerate(self.lengths.tolist())
        ]


@torch.no_grad()
def decode(
    model: StepModel,
    features: dict[str, torch.Tensor],
    tasks: Sequence[str],
    index: AtomicIndex,
    *,
    decoder: str = "constrained",
    automaton: PrefixAutomaton | None = None,
    max_steps: int | None = None,
) -> Decoded:
    """Decode a batch. `p` of a step = the softmax of the step's scores over the allowed
    atomic actions and stop (all of them for greedy), at the chosen one.

    greedy: the argmax over all atomic actions and stop; for the factored heads that is the
    paper's argmax of each head (stop scored as log p(stop) + log p(stop)); runs until every
    sample stopped or `max_steps` (default: the longest plan + 4) steps.
    constrained: the argmax over the atomic actions the automaton allows, stop only when the
    parse is complete; needs `automaton`.
    """
    if decoder not in SEQUENCE_DECODERS:
        raise ValueError(f"unknown decoder {decoder!r}; decoders: {', '.join(SEQUENCE_DECODERS)}")
    if decoder == "constrained" and automaton is None:
        raise ValueError("constrained decoding needs the domain's prefix automaton")
    batch = len(tasks)
    n_obj = index.n_objects
    if max_steps is None:
        max_steps = (automaton.max_plan_len if automaton is not None else 32) + 4
    if decoder == "constrained":
        # A plan never outgrows the automaton's depth; one more step to take the stop.
        max_steps = automaton.max_plan_len + 1
    if automaton is not None:
        # Greedy too follows the automaton while its plan stays a parse prefix (-1 after),
        # for the context it gives the model.
        state_ids = automaton.root_states(tasks)  # (batch,)
    stop = index.stop
    # The start token is one past the last real token on both inputs.
    prev_a = torch.full((batch,), index.n_actions, dtype=torch.long)
    prev_o = torch.full((batch,), n_obj, dtype=torch.long)
    done = torch.zeros(batch, dtype=torch.bool)
    chosen_ids = torch.full((batch, max_steps), stop, dtype=torch.long)
    chosen_p = torch.zeros(batch, max_steps)
    lengths = torch.zeros(batch, dtype=torch.long)
    state = model.begin(features)
    for t in range(max_steps):
        graph = None
        if automaton is not None:
            rows = state_ids.clamp(min=0)  # -1 (left the grammar) reads the dead state 0
            on_grammar = (state_ids >= 0)[:, None]
            graph = {
                "context_object": automaton.context_object[rows],  # (batch, ids + 1)
                # unknown once off the grammar: everything, as in training (ml.train.action_lstm)
                "allowed": automaton.allowed[rows] | ~on_grammar,
            }
            if decoder == "constrained":  # a model may skip scoring what is not allowed
                graph["restrict"] = torch.tensor(True)
        scores, state = model.step(state, prev_a, prev_o, graph)  # (batch, ids + 1)
        if decoder == "constrained":
            scores = scores.masked_fill(~automaton.allowed[state_ids], float("-inf"))
        probs = torch.softmax(scores, dim=1)
        choice = scores.argmax(dim=1)  # (batch,)
        p = probs.gather(1, choice[:, None]).squeeze(1)
        stopping = (choice == stop) | done
        chosen_ids[:, t] = torch.where(stopping, stop, choice)
        chosen_p[:, t] = torch.where(stopping, 0.0, p)
        lengths += (~stopping).long()
        if automaton is not None:
            moving = ~stopping & (state_ids >= 0)
            nxt = automaton.next_state[state_ids.clamp(min=0), choice.clamp(max=stop - 1)]
            state_ids = torch.where(moving, nxt, state_ids)
        done = stopping
        if bool(done.all()):
            break
        safe = choice.clamp(max=stop - 1)
        prev_a = torch.where(done, prev_a, safe // n_obj)
        prev_o = torch.where(done, prev_o, safe % n_obj)
    return Decoded(chosen_ids, chosen_p, lengths, index)
