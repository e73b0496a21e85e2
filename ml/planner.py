"""The planner the service calls: (task, scene) pairs in, plans out, one forward pass a batch.

    planner = Planner(domain, action_model=model)              # or aog_model=..., or both
    results = planner.plan_batch([(task, scene), ...], decoder="constrained")

Decoders: "constrained" (the Action-LSTM through each task's prefix automaton: a valid parse
by construction), "greedy" (the paper's argmax decoding; the plan may leave the grammar, which
`valid_parse` then says), "aog" (the AOG-LSTM's parse: its leaves). An infeasible answer is
the plan [task_fail(task_fail)] with feasible False. The NN baseline answers with its
neighbour's plan whatever the decoder. Each step carries p: the model's probability of that
step given the plan so far (renormalised over what the decoder allowed); for "aog" the product
of the branch probabilities decided since the previous leaf.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import torch

from ml import trie_decode
from ml.decode import compile_domain, decode
from ml.domain.aog import TASK_FAIL_ACTION, AtomicAction
from ml.domain.scene import Scene
from ml.encode.plans import encode_features
from ml.encode.scenes import SceneEncoder
from ml.generate import predict_choices
from ml.models import check_decoder, family, model_kind
from ml.train.context import eval_mode, torch_threads

# Samples per predict_parses call, as generate_samples' default batches them.
GENERATE_BATCH = 512


@dataclass
class PlanResult:
    task: str
    feasible: bool
    steps: list[tuple[AtomicAction, float]] = field(default_factory=list)
    valid_parse: bool = False

    @property
    def plan(self) -> list[AtomicAction]:
        return [step for step, _ in self.steps]


class Planner:
    def __init__(self, domain: Any, action_model: Any = None, aog_model: Any = None) -> None:
        self.domain = domain
        self.action_model = action_model
        self.aog_model = aog_model
        self.index, self.automaton = compile_domain(domain)
        # No scene cache: a service plans a new scene with every request, hashing each one
        # costs a third of encoding it in a batch, and a hit saves little (ml/encode/scenes.py).
        self.scene_encoder = SceneEncoder(domain.vocabulary, cache_size=0)
        self._walked: dict[tuple[str, tuple[int, ...]], _Parse] = {}

    @classmethod
    def for_model(cls, domain: Any, model: Any) -> Planner:
        """A planner around one model of any kind (the AOG-LSTM goes in the aog slot)."""
        if family(model_kind(model)) == "aog_lstm":
            return cls(domain, aog_model=model)
        return cls(domain, action_model=model)

    def resolve_decoder(self, decoder: str) -> str:
        """The decoder that will actually run: an AOG-LSTM-only planner always parses."""
        check_decoder(decoder)
        if self.action_model is None and self.aog_model is not None:
            return "aog"
        if getattr(self.action_model, "kind", "") == "nn" and decoder != "aog":
            return "nn"
        return decoder

    def plan_batch(
        self,
        items: Sequence[tuple[str, Scene]],
        decoder: str = "constrained",
        *,
        threads: int = 1,
    ) -> list[PlanResult]:
        """Plans for `items`, with `threads` torch threads (ml/train/context.py says why one)."""
        with torch_threads(threads):
            return self._plan_batch(items, decoder)

    def _plan_batch(self, items: Sequence[tuple[str, Scene]], decoder: str) -> list[PlanResult]:
        if not items:
            return []
        tasks = [task for task, _ in items]
        self.domain.task_rows(sorted(set(tasks)))  # ValueError naming an unknown task
        resolved = self.resolve_decoder(decoder)
        if resolved == "aog":
            if self.aog_model is None:
                raise ValueError("the 'aog' decoder needs an AOG-LSTM model")
            return self._plan_aog(items)
        if self.action_model is None:
            raise ValueError(f"the {decoder!r} decoder needs an Action-LSTM model")
        model = self.action_model
        scenes = [scene for _, scene in items]
        features = encode_features(self.domain, self.scene_encoder, tasks, scenes)
        with eval_mode(model), torch.inference_mode():
            if resolved == "nn":
                steps = [[(a, 1.0) for a in plan] for plan in model.predict(features)]
                return self._results(tasks, steps)
            if resolved == "constrained" and trie_decode.fits(model, self.automaton, tasks):
                # One pass over the tasks' prefix tries: the same plans and p, without a
                # sequential step per plan step (ml/trie_decode.py says when it pays).
                decoded = trie_decode.decode_trie(
                    model, features, tasks, self.index, self.automaton
                )
            else:
                decoded = decode(
                    model, features, tasks, self.index, decoder=resolved, automaton=self.automaton
                )
        # The answer "infeasible" is the one step task_fail, whatever a greedy decoder adds.
        fail_first = decoded.atomic_ids[:, 0] == self.index.id_of(TASK_FAIL_ACTION)
        decoded.lengths = torch.where(fail_first & (decoded.lengths > 0), 1, decoded.lengths)
        valid = self.automaton.valid_ids(tasks, decoded.atomic_ids, decoded.lengths).tolist()
        return self._results(tasks, decoded.plans(), valid)

    def _results(
        self,
        tasks: Sequence[str],
        steps: list[list[tuple[AtomicAction, float]]],
        valid: Sequence[bool] | None = None,
    ) -> list[PlanResult]:
        out = []
        for task, plan in zip(tasks, steps, strict=True):
            fails = any(a == TASK_FAIL_ACTION for a, _ in plan)
            if plan and plan[0][0] == TASK_FAIL_ACTION:
                plan = plan[:1]
            out.append(PlanResult(task, not fails, plan))
        if valid is None:
            valid = self.automaton.is_valid(tasks, [r.plan for r in out])
        for result, ok in zip(out, valid, strict=True):
            result.valid_parse = bool(ok)
        return out

    def _plan_aog(self, items: Sequence[tuple[str, Scene]]) -> list[PlanResult]:
        model = self.aog_model
        if model.domain is not self.domain and model.domain.hash() != self.domain.hash():
            raise ValueError("the model was trained on another domain (its AOG hash differs)")
        out = []
        # The greedy parses, as generate_samples labels them (in its batches), without what
        # only sample generation reads (every or-node's whole distribution per sample, the
        # uncertainty ranking): per plan, its choices and their probabilities.
        for start in range(0, len(items), GENERATE_BATCH):
            chunk = items[start : start + GENERATE_BATCH]
            tasks = [task for task, _ in chunk]
            scenes = [scene for _, scene in chunk]
            parses = predict_choices(model, tasks, scenes, scene_encoder=self.scene_encoder)
            for task, (chosen, chosen_p) in zip(tasks, parses, strict=True):
                parse = self._parse(task, tuple(chosen))
                steps = _step_probs(parse, chosen_p)
                out.append(PlanResult(task, parse.feasible, steps[: parse.kept], parse.valid))
        return out

    def _parse(self, task: str, choices: tuple[int, ...]) -> _Parse:
        """What a parse of `task` answers whatever the scene: its plan, the leaves before each
        or-node decision, and the result's feasible, kept steps and valid_parse (as
        `_results` says them). A task has a few hundred parses at most, so each is worked out
        once per planner."""
        key = (task, choices)
        found = self._walked.get(key)
        if found is None:
            aog = self.domain.tasks[task].aog
            reached = [len(aog.walk(list(choices[:k])).plan) for k in range(len(choices))]
            plan = aog.plan(list(choices))
            feasible = not any(a == TASK_FAIL_ACTION for a in plan)
            kept = 1 if plan and plan[0] == TASK_FAIL_ACTION else len(plan)
            valid = bool(self.automaton.is_valid([task], [plan[:kept]])[0])
            found = self._walked[key] = _Parse(plan, reached, feasible, kept, valid)
        return found


@dataclass(frozen=True)
class _Parse:
    plan: list[AtomicAction]
    reached: list[int]  # per or-node decision k, how many leaves precede it
    feasible: bool
    kept: int  # the steps a result keeps: only task_fail where the plan starts with it
    valid: bool


def _step_probs(parse: _Parse, chosen_p: Sequence[float]) -> list[tuple[AtomicAction, float]]:
    """Each leaf's p: the product of the branch probabilities chosen since the previous
    leaf (1 for a leaf the graph forces). chosen_p: per or-node decision, its probability."""
    plan, reached = parse.plan, parse.reached
    probs = [1.0] * len(plan)
    for k, p in enumerate(chosen_p):
        leaf = reached[k]
        if leaf < len(plan):
            probs[leaf] *= p
    return list(zip(plan, probs, strict=True))
