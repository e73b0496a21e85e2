"""Sample generation: the AOG-LSTM labels pool items greedily, with an uncertainty per sample.

Every sample of a batch decodes together, one or-node per step: the parse states
(task, choice prefix) are numbered up front (ml.encode.parse_states.ParseStates), so a step
is one model step plus a table lookup of the next state; no per-sample Python until the results are
written out. Where a step's scores depend on the parse state alone (our AOG-LSTM without its
LSTM, the product's configuration), a small batch instead scores every state of its tasks at
once and walks each parse through that table: one model call instead of one per or-node.
A sample's uncertainty is the mean entropy (nats) of its or-node distributions;
`generate_samples` ranks the samples by it, most uncertain first.

    from ml.generate import generate_samples
    samples = generate_samples(model, domain, pool_items, batch_size=512)

Threads: one by default (`threads=`); ml/train/context.py says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from ml.domain.aog import AtomicAction
from ml.domain.domain import Domain
from ml.domain.scene import Scene
from ml.encode.parse_states import COMPLETE
from ml.encode.parses import encode_batch
from ml.encode.scenes import SceneEncoder
from ml.models.aog_lstm import AOGLSTM
from ml.models.ensemble import AOGLSTMEnsemble
from ml.samples import GeneratedSample, PoolItem
from ml.train.context import eval_mode, torch_threads


@dataclass
class Parses:
    """Greedy parses of a batch: choices (B, T) with -1 after the end, distributions
    (B, T, n_b) (zeros after the end and on branches an or-node lacks), lengths (B,),
    and entropy (B, T) in nats."""

    choices: torch.Tensor
    distributions: torch.Tensor
    lengths: torch.Tensor
    entropy: torch.Tensor

    @property
    def uncertainty(self) -> torch.Tensor:
        """Mean entropy of each sample's or-node distributions (B,)."""
        return self.entropy.sum(1) / self.lengths.clamp(min=1)


def entropy(probs: torch.Tensor) -> torch.Tensor:
    """Entropy in nats over the last dimension; zero-probability branches contribute 0."""
    logs = torch.where(probs > 0, probs.clamp(min=1e-30).log(), torch.zeros_like(probs))
    return -(probs * logs).sum(-1)


# A batch whose tasks have more parse states than this, together, decodes step by step: the
# one-pass work grows with the states, the step-by-step decoder's with the or-nodes decided.
# Measured on the household domain (1 thread, 30-44 states a sample, CPU per plan): one pass
# 2.1x faster for one sample, 1.8x for 8, 1.0-1.05x at 24 (about 1,000 states), as fast at 32,
# 1.5x slower at 64 and 2x at 128 (docs/benchmarks.md, fifth pass).
MAX_STATES = 1024

# (task, choices) -> the parse's plan and the branch count of each or-node it decides.
Walks = dict[tuple[str, tuple[int, ...]], tuple[tuple[AtomicAction, ...], list[int]]]


@torch.inference_mode()
def predict_parses(
    model: AOGLSTM | AOGLSTMEnsemble,
    tasks: Sequence[str],
    scenes: Sequence[Scene],
    *,
    scene_encoder: SceneEncoder | None = None,
) -> Parses:
    """Greedy parses for one batch of (task, scene): every state of the tasks' parse trees
    scored in one pass where the model allows it and the batch is small, else every sample
    stepping together. Both give the same parses and distributions. `scene_encoder`: see
    `encode_batch`."""
    with eval_mode(model):
        ctx, roots, indexed, transitions = _begin(model, tasks, scenes, scene_encoder)
        if _in_one_pass(model, indexed):
            return _parse_in_one_pass(model, ctx, roots, indexed)
        return _parse_step_by_step(model, ctx, roots, transitions)


@torch.inference_mode()
def predict_choices(
    model: AOGLSTM | AOGLSTMEnsemble,
    tasks: Sequence[str],
    scenes: Sequence[Scene],
    *,
    scene_encoder: SceneEncoder | None = None,
) -> list[tuple[list[int], list[float]]]:
    """Per sample, `predict_parses`' choices and each choice's probability (the same values):
    what a planner reads, without the whole distributions and entropies."""
    with eval_mode(model):
        ctx, roots, indexed, transitions = _begin(model, tasks, scenes, scene_encoder)
        if _in_one_pass(model, indexed):
            probs, _ = _scored_in_one_pass(model, ctx, roots, indexed)
            choice_list = probs.argmax(-1).tolist()
            prob_list = probs.tolist()
            next_state = model.states.transition_rows()
            out = []
            for b, ((_, position), root) in enumerate(zip(indexed, roots.tolist(), strict=True)):
                state, chosen, chosen_p = root, [], []
                while state != COMPLETE:
                    i = position[state]
                    c = choice_list[b][i]
                    chosen.append(c)
                    chosen_p.append(prob_list[b][i][c])
                    state = next_state[state][c]
                out.append((chosen, chosen_p))
            return out
        parses = _parse_step_by_step(model, ctx, roots, transitions)
    lengths = parses.lengths.tolist()
    picked = parses.distributions.gather(2, parses.choices.clamp(min=0).unsqueeze(-1))
    chosen = parses.choices.tolist()
    chosen_p = picked.squeeze(-1).tolist()
    return [(chosen[i][:n], chosen_p[i][:n]) for i, n in enumerate(lengths)]


def _begin(
    model: AOGLSTM | AOGLSTMEnsemble,
    tasks: Sequence[str],
    scenes: Sequence[Scene],
    scene_encoder: SceneEncoder | None,
) -> tuple[dict, torch.Tensor, list[tuple[torch.Tensor, dict[int, int]]], torch.Tensor]:
    """The decoding context, each sample's root state, its task's states (a tensor, and each
    state's position in it) and the transitions."""
    batch, _ = encode_batch(model.codec, tasks, scenes, scene_encoder=scene_encoder)
    transitions = model.states.transitions()
    n_states = model.states.tensors()["n_branches"].shape[0]
    if transitions.shape[0] != n_states:
        raise RuntimeError("parse states were added after expand_all; a bug")
    ctx = model.begin(batch)
    indexed = [model.states.task_index(row) for row in batch.rows.tolist()]
    return ctx, batch.states[:, 0], indexed, transitions


def _in_one_pass(
    model: AOGLSTM | AOGLSTMEnsemble, indexed: Sequence[tuple[torch.Tensor, dict[int, int]]]
) -> bool:
    return _scores_states_at_once(model) and sum(len(ids) for ids, _ in indexed) <= MAX_STATES


def _scores_states_at_once(model: AOGLSTM | AOGLSTMEnsemble) -> bool:
    """Whether a step's scores depend on the parse state alone (no LSTM state carried from
    the previous step), so that every state can be scored at once: a single model with the
    base class's step (not overridden, on the class or the object) and no LSTM."""
    step = getattr(model.step, "__func__", None)
    return isinstance(model, AOGLSTM) and step is AOGLSTM.step and not model.uses_lstm


def _parse_step_by_step(
    model: AOGLSTM | AOGLSTMEnsemble,
    ctx: dict,
    states: torch.Tensor,
    transitions: torch.Tensor,
) -> Parses:
    size = states.shape[0]
    active = torch.ones(size, dtype=torch.bool)
    choices, dists, ents = [], [], []
    max_steps = transitions.shape[0] + 1  # a parse never revisits a state
    for _ in range(max_steps):
        probs = model.step(ctx, states).softmax(-1)  # (B, n_b)
        choice = probs.argmax(-1)  # (B,)
        choices.append(torch.where(active, choice, -1))
        dists.append(probs * active.unsqueeze(-1))
        ents.append(entropy(probs) * active)
        nxt = transitions[states, choice]
        active = active & (nxt != COMPLETE)
        if not active.any():
            break
        # Finished samples keep stepping on their last state (masked): cheaper than
        # re-slicing every tensor of the decoding context each step.
        states = torch.where(active, nxt, states)
    choice_t = torch.stack(choices, 1)
    return Parses(choice_t, torch.stack(dists, 1), (choice_t >= 0).sum(1), torch.stack(ents, 1))


def _parse_in_one_pass(
    model: AOGLSTM,
    ctx: dict,
    roots: torch.Tensor,
    indexed: Sequence[tuple[torch.Tensor, dict[int, int]]],
) -> Parses:
    """Score every state of each sample's task in one `_scores` call (states play the role of
    steps), then walk each parse from its root through the scored table. `indexed`: per
    sample, its task's states and each state's position among them."""
    probs, width = _scored_in_one_pass(model, ctx, roots, indexed)
    size = len(indexed)
    choice = probs.argmax(-1)  # (B, S)
    choice_list = choice.tolist()
    next_state = model.states.transition_rows()
    # The walk: per sample, the flat (b * S + position) of each state its parse passes.
    picked: list[list[int]] = []
    for b, ((_, position), root) in enumerate(zip(indexed, roots.tolist(), strict=True)):
        state, path = root, []
        while state != COMPLETE:
            i = position[state]
            path.append(b * width + i)
            state = next_state[state][choice_list[b][i]]
        picked.append(path)
    steps = max(map(len, picked))
    flat = torch.tensor([path + [0] * (steps - len(path)) for path in picked])  # (B, T)
    active = torch.tensor([[t < len(path) for t in range(steps)] for path in picked])
    rows = probs.view(size * width, -1)[flat]  # (B, T, n_b)
    choices = torch.where(active, choice.view(-1)[flat], -1)
    return Parses(
        choices,
        rows * active.unsqueeze(-1),
        active.sum(1),
        entropy(rows) * active,
    )


def _scored_in_one_pass(
    model: AOGLSTM,
    ctx: dict,
    roots: torch.Tensor,
    indexed: Sequence[tuple[torch.Tensor, dict[int, int]]],
) -> tuple[torch.Tensor, int]:
    """The branch probabilities (B, S, n_b) at every state of each sample's task, and S."""
    size, width = len(indexed), max(len(ids) for ids, _ in indexed)
    # (B, S): each sample's task states, padded with its root (scored, never read).
    if size == 1:
        states = indexed[0][0][None]
    else:
        states = roots[:, None].repeat(1, width)
        for b, (ids, _) in enumerate(indexed):
            states[b, : len(ids)] = ids
    return model._scores(ctx, states, None).softmax(-1), width


def generate_samples(
    model: AOGLSTM | AOGLSTMEnsemble,
    domain: Domain,
    pool_items: Sequence[PoolItem],
    batch_size: int = 512,
    *,
    threads: int = 1,
    walks: Walks | None = None,
    scene_encoder: SceneEncoder | None = None,
) -> list[GeneratedSample]:
    """Label every pool item with its greedy parse; ranked by uncertainty, descending.

    A planner that labels one scene a call passes its own `walks` (where each (task, parse)'s
    plan and or-node widths are kept across calls; a few hundred parses per domain) and its
    own `scene_encoder` (one that caches nothing: it never sees a scene twice)."""
    if batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r}; must be >= 1")
    # The same object is the same domain: hashing it (a JSON dump of every AOG) costs more
    # than planning one scene.
    if model.domain is not domain and model.domain.hash() != domain.hash():
        raise ValueError("the model was trained on another domain (its AOG hash differs)")
    with torch_threads(threads):
        walked = {} if walks is None else walks
        return _generate(model, domain, pool_items, batch_size, walked, scene_encoder)


def _generate(
    model: AOGLSTM | AOGLSTMEnsemble,
    domain: Domain,
    pool_items: Sequence[PoolItem],
    batch_size: int,
    walked: Walks,
    scene_encoder: SceneEncoder | None,
) -> list[GeneratedSample]:
    out: list[tuple[float, int, GeneratedSample]] = []
    # Parses repeat across scenes (a few hundred distinct per domain): walk each once.
    for start in range(0, len(pool_items), batch_size):
        chunk = pool_items[start : start + batch_size]
        tasks, scenes = [p.task for p in chunk], [p.scene for p in chunk]
        parses = predict_parses(model, tasks, scenes, scene_encoder=scene_encoder)
        lengths = parses.lengths.tolist()
        choices = parses.choices.tolist()
        dists = parses.distributions.tolist()
        uncertainty = parses.uncertainty.tolist()
        for i, item in enumerate(chunk):
            chosen = tuple(choices[i][: lengths[i]])
            key = (item.task, chosen)
            if key not in walked:
                aog = domain.task(item.task).aog
                walk = aog.walk(chosen)
                walked[key] = (walk.plan, [aog.n_branches(n) for n in walk.or_nodes])
            plan, widths = walked[key]
            distributions = tuple(tuple(dists[i][t][:w]) for t, w in enumerate(widths))
            sample = GeneratedSample(
                task=item.task,
                scene=item.scene,
                choices=chosen,
                distributions=distributions,
                plan=plan,
                uncertainty=uncertainty[i],
                sample_id=item.sample_id,
            )
            out.append((-uncertainty[i], start + i, sample))
    out.sort(key=lambda x: (x[0], x[1]))
    return [s for _, _, s in out]
