"""Constrained decoding in one pass: score every state of the task's prefix trie, then walk it.

`ml.decode.decode(..., decoder="constrained")` runs the model step by step (up to the longest
plan + 1 sequential steps of small tensor operations). But what the model scores at a step
depends only on the plan so far, that is on the state of the task's prefix automaton, and the
states of one task are few (the household's largest task has 129 parses). So:

1. per task, once: the trie's root-to-leaf paths as teacher-forcing inputs, one
   representative (path, step) per state, and each state's graph rows (what the model's
   candidate scorer reads: the allowed atomic actions and each one's graph context);
2. per batch: the recurrent network over every path of every item's task in one call, then
   the candidate scorer over every state at once (states play the role of steps);
3. the greedy walk from the root: at each state the same argmax and the same renormalised p
   as the step-by-step decoder, read from the scored table.

The result is `ml.decode.Decoded`, the same plans and probabilities as the step-by-step
decoder (tests/test_trie_decode.py compares them on many scenes and tasks). It serves the
Action-LSTM family through its own `begin`, `_inputs`, `_logits`, `_scores` and
`_candidate_logits`: a model that overrides `begin` or `step` is decoded step by step
(`supports` says which).
The cost grows with the number of states of the tasks decoded, the step-by-step decoder's
with the number of steps; `ml.planner` picks this one for small batches, where a step's cost
is mostly fixed overhead.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch

from ml.decode import Decoded, PrefixAutomaton
from ml.encode.plans import AtomicIndex
from ml.models.action_lstm import ActionLSTM
from ml.models.action_lstm_ours import ActionLSTMOurs
from ml.models.relational import NEG, track_plan

# A batch whose tasks have more states than this, together, is decoded step by step: the
# one-pass work grows with the states, the step-by-step decoder's with the steps. Measured on
# the household domain (1 thread): one item, 1.7x faster; 8 items (about 1,000 states),
# 2x; 64 items (about 8,000), 1.5x slower.
MAX_STATES = 2048


@dataclass(frozen=True)
class TaskTrie:
    """One task's prefix trie, as the tensors the one-pass decoder reads."""

    states: torch.Tensor  # (S,) automaton state ids; local state 0 = the task's root
    prev_action: torch.Tensor  # (P, T) teacher-forcing inputs of the root-to-leaf paths
    prev_object: torch.Tensor  # (P, T)
    representative: torch.Tensor  # (S,) flat index (path * T + step) where each state is seen
    children: tuple[dict[int, int], ...]  # per local state: atomic id -> local child state
    # Per state, what depends on the plan so far only (not on the scene or the model):
    last_object: torch.Tensor  # (S, n_actions) ml.models.relational.track_plan's
    has_action: torch.Tensor  # (S, n_actions)
    entered_by: torch.Tensor  # (S,) the object of the step into the state (start: agent)
    allowed: torch.Tensor  # (S, ids + 1) the automaton's rows
    context_object: torch.Tensor  # (S, ids + 1)

    @property
    def n_states(self) -> int:
        return int(self.states.shape[0])


def supports(model: Any) -> bool:
    """Whether `model` decodes through the one-pass path: the Action-LSTM family (the paper's
    and ours, and the baselines that only change the recurrence) with the base classes'
    step interface, and so the same scores per state."""
    cls = type(model)
    if not isinstance(model, ActionLSTM) or cls._advance is not ActionLSTM._advance:
        return False
    base = ActionLSTMOurs if isinstance(model, ActionLSTMOurs) else ActionLSTM
    return cls.begin is base.begin and cls.step is base.step


def _ours(model: Any) -> bool:
    return isinstance(model, ActionLSTMOurs)


@functools.lru_cache(maxsize=8)
def _tries(automaton: PrefixAutomaton) -> dict[str, TaskTrie]:
    index = automaton.index
    n_obj, stop = index.n_objects, index.stop
    table = automaton.next_state.tolist()
    out = {}
    for task, root in zip(automaton.task_names, automaton.roots.tolist(), strict=True):
        # Depth-first from the root: local ids in discovery order, the paths to each leaf.
        local = {root: 0}
        children: list[dict[int, int]] = [{}]
        paths: list[list[int]] = []
        found: list[tuple[int, int]] = [(0, 0)]  # per local state: (path, step) seen at
        stack = [(root, [])]
        while stack:
            state, path = stack.pop()
            row = table[state]
            moves = [(atomic_id, nxt) for atomic_id, nxt in enumerate(row) if nxt >= 0]
            if not moves:
                paths.append(path)
                continue
            for atomic_id, nxt in reversed(moves):
                if nxt not in local:
                    local[nxt] = len(children)
                    children.append({})
                    found.append((-1, len(path) + 1))
                children[local[state]][atomic_id] = local[nxt]
                stack.append((nxt, [*path, atomic_id]))
        # Every state lies on some path to a leaf; take the first such path for each.
        steps = max(len(p) for p in paths) + 1
        prev_a = torch.full((len(paths), steps), index.n_actions, dtype=torch.long)
        prev_o = torch.full((len(paths), steps), n_obj, dtype=torch.long)
        for p, path in enumerate(paths):
            state = root
            for t, atomic_id in enumerate(path):
                a, o = divmod(atomic_id, n_obj)
                prev_a[p, t + 1], prev_o[p, t + 1] = a, o
                state = table[state][atomic_id]
                slot = local[state]
                if found[slot][0] < 0:
                    found[slot] = (p, t + 1)
        assert all(p >= 0 for p, _ in found), f"trie of {task}: a state on no path"
        assert stop not in {a for c in children for a in c}
        states = torch.tensor(sorted(local, key=local.__getitem__), dtype=torch.long)
        representative = torch.tensor([p * steps + t for p, t in found], dtype=torch.long)
        last, has = track_plan(prev_a, prev_o, index.n_actions, n_obj)  # (P, T, n_actions)
        out[task] = TaskTrie(
            states,
            prev_a,
            prev_o,
            representative,
            tuple(children),
            last.reshape(-1, index.n_actions)[representative],
            has.reshape(-1, index.n_actions)[representative],
            prev_o.flatten()[representative],
            automaton.allowed[states],
            automaton.context_object[states],
        )
    return out


def task_tries(automaton: PrefixAutomaton) -> dict[str, TaskTrie]:
    """Every task's trie tables, built once per automaton."""
    return _tries(automaton)


def fits(model: Any, automaton: PrefixAutomaton, tasks: Sequence[str]) -> bool:
    """Whether `model` and a batch of `tasks` take the one-pass decoder: a supported model
    and few enough states in all."""
    if not supports(model):
        return False
    tries = task_tries(automaton)
    return sum(tries[t].n_states for t in tasks) <= MAX_STATES


@torch.no_grad()
def decode_trie(
    model: Any,
    features: dict[str, torch.Tensor],
    tasks: Sequence[str],
    index: AtomicIndex,
    automaton: PrefixAutomaton,
) -> Decoded:
    """Constrained decoding of a batch, as `ml.decode.decode(..., decoder="constrained")`."""
    tries = task_tries(automaton)
    batch = len(tasks)
    per_item = [tries[t] for t in tasks]
    width = max(t.n_states for t in per_item)
    # --- the recurrent network over every path of every item, in one call -------------------
    context = model.begin(features)[1]  # (rnn state, context[, plan tracking])
    steps = max(t.prev_action.shape[1] for t in per_item)
    prev_a = torch.cat([_pad(t.prev_action, steps, index.n_actions) for t in per_item])
    prev_o = torch.cat([_pad(t.prev_object, steps, index.n_objects) for t in per_item])
    owner = torch.cat(
        [torch.full((t.prev_action.shape[0],), b, dtype=torch.long) for b, t in enumerate(per_item)]
    )  # (paths,) the item each path belongs to
    h0 = context["h0"].index_select(0, owner)
    path_context = dict(context)
    if "distances" in context:
        path_context["distances"] = context["distances"].index_select(0, owner)
    x = model._inputs(prev_a, prev_o, path_context)  # (paths, T, n_in)
    out, _ = model.rnn(x, model._initial_state(h0))  # (paths, T, hidden)
    # --- each state's row: (batch, width) into the flattened (paths * T) -------------------
    if batch == 1:
        flat = per_item[0].representative
    else:
        gather, start = torch.zeros((batch, width), dtype=torch.long), 0
        for b, trie in enumerate(per_item):
            path, t = (
                trie.representative.div(trie.prev_action.shape[1], rounding_mode="floor"),
                (trie.representative % trie.prev_action.shape[1]),
            )
            gather[b, : trie.n_states] = (path + start) * steps + t
            start += trie.prev_action.shape[0]
        flat = gather.flatten()
    hidden = out.reshape(-1, out.shape[-1])[flat].view(batch, width, -1)  # (batch, S, hidden)
    logits = model._logits(hidden)
    allowed_ids = _stacked(per_item, width, "allowed", False)  # (batch, S, ids + 1)
    if _ours(model):
        table = _ours_scores(model, per_item, width, context, hidden, logits)
    else:
        table = model._scores(tuple(t.reshape(batch * width, -1) for t in logits))
        table = table.view(batch, width, -1)
    # --- what the step-by-step decoder does with a step's scores, for every state -----------
    scores = table.masked_fill(~allowed_ids, float("-inf"))
    probs = torch.softmax(scores, dim=-1)
    choice = scores.argmax(dim=-1)  # (batch, S)
    p = probs.gather(-1, choice[..., None]).squeeze(-1)
    return _walk(per_item, choice.tolist(), p.tolist(), index, automaton.max_plan_len + 1)


def _stacked(per_item: Sequence[TaskTrie], width: int, name: str, pad: Any) -> torch.Tensor:
    """(batch, width, ...) of each item's per-state `name`, padded with `pad`."""
    if len(per_item) == 1:
        return getattr(per_item[0], name)[None]
    parts = []
    for trie in per_item:
        value = getattr(trie, name)
        missing = width - value.shape[0]
        if missing:
            value = torch.cat([value, value.new_full((missing, *value.shape[1:]), pad)])
        parts.append(value)
    return torch.stack(parts)


def _ours_scores(
    model: Any,
    per_item: Sequence[TaskTrie],
    width: int,
    context: dict[str, Any],
    hidden: torch.Tensor,
    logits: tuple[torch.Tensor, ...],
) -> torch.Tensor:
    """(batch, S, ids + 1): the step's table of `ActionLSTM.step` at every state."""
    batch = len(per_item)
    spec = model.spec
    agent = spec.n_objects
    last = _stacked(per_item, width, "last_object", agent)  # (batch, S, n_actions)
    has = _stacked(per_item, width, "has_action", 0.0)
    state_prev_o = _stacked(per_item, width, "entered_by", agent)  # (batch, S)
    cols = model.candidates.cand_table
    # The decoder's automaton rows are over atomic ids (+ stop): the model reads its candidates.
    graph_context = _stacked(per_item, width, "context_object", agent)[..., cols]  # (batch, S, J)
    allowed = _stacked(per_item, width, "allowed", False)[..., cols]
    if batch == 1:
        # One item: every state is a row of its own (the item's tensors broadcast, no copy)
        # scoring only its allowed candidates, as the step decoder does.
        joint = _score_states_apart(
            model, context, hidden, logits, last, has, state_prev_o, graph_context, allowed
        )
    else:
        # Several: the states of an item share one selection, every candidate allowed
        # somewhere in its trie (copying the item's tensors per state would cost more).
        union = allowed.any(dim=1)  # (batch, J)
        count = max(1, int(union.sum(dim=1).max()))
        select = union.float().topk(count, dim=1).indices  # (batch, M) allowed ones first
        joint = model._candidate_logits(
            context, hidden, logits, last, has, state_prev_o, graph_context, allowed, select
        )  # (batch, S, M)
        picked = allowed.gather(2, select[:, None].expand(batch, width, count))
        chosen = joint.masked_fill(~picked, NEG)
        joint = joint.new_full(allowed.shape, NEG).scatter(
            2, select[:, None].expand(batch, width, count), chosen
        )
    n_ids = spec.n_actions * spec.n_objects + 1
    table = joint.new_full((batch, width, n_ids), NEG)
    return table.index_copy(2, cols, torch.log_softmax(joint, dim=-1))


def _score_states_apart(
    model: Any,
    context: dict[str, Any],
    hidden: torch.Tensor,
    logits: tuple[torch.Tensor, ...],
    last: torch.Tensor,
    has: torch.Tensor,
    prev_o: torch.Tensor,
    graph_context: torch.Tensor,
    allowed: torch.Tensor,
) -> torch.Tensor:
    """(1, S, J) joint scores of one item's S states, each as a batch row of one step."""
    states = hidden.shape[1]

    def rows(t: torch.Tensor) -> torch.Tensor:  # (1, S, ...) -> (S, 1, ...)
        return t.transpose(0, 1)

    def spread(t: torch.Tensor) -> torch.Tensor:  # (1, ...) -> (S, ...), a view
        return t.expand(states, *t.shape[1:])

    per_state = {
        key: tuple(spread(t) for t in value) if isinstance(value, tuple) else spread(value)
        for key, value in context.items()
        if key in ("distances", "rows", "prepared", "feasible")
    }
    allowed_rows = allowed[0]  # (S, J)
    width = max(1, int(allowed_rows.sum(dim=1).max()))
    select = allowed_rows.float().topk(width, dim=1).indices  # (S, M) allowed ones first
    joint = model._candidate_logits(
        per_state,
        rows(hidden),
        tuple(rows(t) for t in logits),
        rows(last),
        rows(has),
        rows(prev_o),
        rows(graph_context),
        rows(allowed),
        select,
    )[:, 0]  # (S, M)
    chosen = joint.masked_fill(~allowed_rows.gather(1, select), NEG)
    return joint.new_full(allowed_rows.shape, NEG).scatter(1, select, chosen)[None]


def _walk(
    per_item: Sequence[TaskTrie],
    choice: list[list[int]],
    p: list[list[float]],
    index: AtomicIndex,
    max_steps: int,
) -> Decoded:
    stop = index.stop
    batch = len(per_item)
    ids = torch.full((batch, max_steps), stop, dtype=torch.long)
    probs = torch.zeros(batch, max_steps)
    lengths = torch.zeros(batch, dtype=torch.long)
    for b, trie in enumerate(per_item):
        state, plan, plan_p = 0, [], []
        while len(plan) < max_steps:
            atomic_id = choice[b][state]
            if atomic_id == stop:
                break
            plan.append(atomic_id)
            plan_p.append(p[b][state])
            state = trie.children[state][atomic_id]
        n = len(plan)
        if n:
            ids[b, :n] = torch.tensor(plan)
            probs[b, :n] = torch.tensor(plan_p)
        lengths[b] = n
    return Decoded(ids, probs, lengths, index)


def _pad(t: torch.Tensor, steps: int, value: int) -> torch.Tensor:
    if t.shape[1] == steps:
        return t
    return torch.cat([t, t.new_full((t.shape[0], steps - t.shape[1]), value)], dim=1)
