"""The planning service behind POST /plan: validation, the active models, the micro-batcher.

A request is validated against the domain first (task name, scene per spec §2) so that a bad
item never reaches a batch; valid items go through `app.batching.MicroBatcher`, whose batches
call `ml.planner.Planner.plan_batch` with the models the registry's cache holds at that moment.
One batch is served by one model version, which its responses name.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from app.batching import MicroBatcher
from app.decoder_choice import DecoderChoice, choose_decoder
from app.errors import ApiError, invalid, scene_error
from app.plan_answer import plan_answers
from app.plan_workers import ModelSet, PlanWorker, PlanWorkers
from app.schemas import PlanRequest
from app.schemas.base import MAX_ATTRIBUTES, MAX_NAME, MAX_SCENE_OBJECTS, REQUEST_DECODERS
from ml.domain.errors import SceneError
from ml.domain.scene import Scene
from ml.encode.scene_json import SceneReader
from ml.encode.scenes import SceneEncoder, SceneRows
from ml.models import DECODERS

log = logging.getLogger(__name__)

# POST /plan/batch's forward passes: in batches of 256 a plan costs less CPU than in 128s
# (both decoders step by step at these sizes: 20% less for "aog", 20% for "constrained",
# in-process), and 512 only 10-15% less again while holding the forward thread (and a lone
# request behind it) twice as long (docs/benchmarks.md, fifth pass).
BULK_BATCH_SIZE = 256

# Which model each decoder runs (the registry's), and the job that produces it (named in the 503).
DECODER_MODEL = DECODERS
PRODUCING_JOB = {"action_lstm": "train_action_lstm", "aog_lstm": "train_aog_lstm"}


class LoadedModel(Protocol):
    model: Any
    version: int
    metrics: dict


class ModelSource(Protocol):
    """What the planner needs from app.model_cache.ModelCache: the loaded active models."""

    def get(self, kind: str) -> LoadedModel | None: ...


# The fields of a POST /plan body (PlanRequest's).
_REQUEST_FIELDS = frozenset(("task", "scene", "decoder"))


@dataclass(frozen=True)
class PlanItem:
    """A validated request: what one batch slot holds (the scene as a Scene, or as the
    encoder's rows when it was read straight from the request, `PlanService.plain_item` and
    `typed_item`)."""

    task: str
    scene: Scene | SceneRows


class NoActiveModel(ApiError):
    """503: the decoder's model kind has no active version loaded; names the job to run."""

    def __init__(self, kind: str) -> None:
        job = PRODUCING_JOB.get(kind, "pipeline")
        super().__init__(
            503,
            f"no active {kind} model: run the {job!r} job (or 'pipeline', which trains both "
            'models), e.g. POST /api/jobs {"kind": "pipeline"}, then retry',
            code="no_active_model",
            detail={"kind": kind, "job": job},
        )
        self.kind = kind


class PlanService:
    """Validates /plan requests and answers them in micro-batches."""

    def __init__(
        self,
        domain: Any,
        models: ModelSource,
        *,
        max_batch_size: int = 64,
        max_wait_ms: float = 5.0,
        batching: bool = True,
        torch_threads: int = 1,
        inline_lone: bool = True,
        workers: int = 0,
    ) -> None:
        self.domain = domain
        self.models = models
        self.torch_threads = torch_threads
        self.batcher = MicroBatcher(
            self._run_batch,
            max_batch_size=max_batch_size,
            max_wait_ms=max_wait_ms,
            enabled=batching,
            bulk_batch_size=max(max_batch_size, BULK_BATCH_SIZE),
            inline_lone=inline_lone,
        )
        # Planner objects precompile the task automata: rebuilt only when a model changes.
        self._planner: Any = None
        # plain_item's reader, for the serving domain's vocabulary (None: no fast path).
        self._reader: tuple[Any, SceneReader | None] | None = None
        # Planner processes for POST /plan/batch's chunks, and the models they were sent.
        self.workers = PlanWorkers(workers)
        self._model_set: ModelSet | None = None
        self._model_set_lock = threading.Lock()

    async def start(self) -> None:
        await self.batcher.start()

    async def stop(self) -> None:
        # The workers first: a chunk whose worker stops falls back to the forward thread.
        try:
            await self.workers.stop()
        finally:
            await self.batcher.stop()

    # --- validation --------------------------------------------------------------------------

    @property
    def bulk_batch_size(self) -> int:
        """How many items of a caller's list (POST /plan/batch) one forward pass takes."""
        return self.batcher.bulk_batch_size

    def validate(
        self,
        request: PlanRequest,
        prefix: Sequence[str | int] = ("body",),
        *,
        scene_dict: dict[str, Any] | None = None,
    ) -> PlanItem:
        """The request as domain objects, or a 422 naming the field and the allowed values.
        `scene_dict`: the scene as sent, when the caller holds it (the request validated it
        already; dumping the model again would only cost)."""
        loc = list(prefix)
        domain = self.serving_domain()
        if request.task not in domain.tasks:
            message = f"unknown task {request.task!r}"
            if self.domain is not domain and request.task in self.domain.tasks:
                message += " to the active models (added since they were trained: retrain)"
            raise invalid(loc + ["task"], message, list(domain.task_names))
        if scene_dict is None:
            scene_dict = request.scene.model_dump(by_alias=True, exclude_none=True)
        try:
            scene = Scene.from_dict(scene_dict, domain.vocabulary)
        except SceneError as exc:
            raise scene_error(exc, loc + ["scene"]) from None
        return PlanItem(request.task, scene)

    def plain_item(self, raw: Any) -> tuple[PlanItem, str] | None:
        """A /plan body as sent (parsed JSON) to (item, resolved decoder) in one pass, when it
        is plainly valid (`ml.encode.scene_json`: the common form, which both PlanRequest
        and `validate` accept); None for anything else, whose errors PlanRequest and
        `validate` then give as ever. The same item as theirs: its scene as the encoder's
        rows, which encode to the same tensors (tests/test_plan_plain.py)."""
        if type(raw) is not dict or not raw.keys() <= _REQUEST_FIELDS:
            return None
        task, decoder = raw.get("task"), raw.get("decoder", "auto")
        if type(task) is not str or type(decoder) is not str:
            return None
        reader = self._plain_reader(task, decoder)
        if reader is None:
            return None
        rows = reader.rows(raw.get("scene"))
        if rows is None:
            return None
        return PlanItem(task, rows), self.resolve(decoder)

    def typed_item(self, request: Any) -> tuple[PlanItem, str] | None:
        """`plain_item` for a request the typed decoder read (app.plan_batch_body.TypedRequest,
        its JSON types checked): the same item and decoder where it is plainly valid
        (tests/test_plan_plain.py), else None."""
        task, decoder = request.task, request.decoder
        reader = self._plain_reader(task, decoder)
        if reader is None:
            return None
        scene = request.scene
        agent = scene.agent
        rows = reader.typed_rows(scene.objects, None if agent is None else (agent.x, agent.y))
        if rows is None:
            return None
        return PlanItem(task, rows), self.resolve(decoder)

    def _plain_reader(self, task: str, decoder: str) -> SceneReader | None:
        """The reader of a plain request's scene, for a known task and an API decoder; None
        where there is none (then the request is not plain)."""
        if decoder not in REQUEST_DECODERS:
            return None
        domain = self.serving_domain()
        reader = self._reader_for(domain)
        if reader is None or task not in domain.tasks:
            return None
        return reader

    def _reader_for(self, domain: Any) -> SceneReader | None:
        vocabulary = domain.vocabulary
        if self._reader is None or self._reader[0] is not vocabulary:
            # The reader accepts only names the domain knows; PlanRequest's bounds on names
            # and counts must hold for all of them, or it would accept what PlanRequest refuses.
            names = [*domain.tasks, *vocabulary.class_names]
            for _, specs in vocabulary.classes:
                names += [spec.name for spec in specs]
                names += [value for spec in specs for value in spec.values]
            fits = (
                all(1 <= len(name) <= MAX_NAME for name in names)
                and len(vocabulary.classes) <= MAX_SCENE_OBJECTS
                and all(len(specs) <= MAX_ATTRIBUTES for _, specs in vocabulary.classes)
            )
            reader = SceneReader(SceneEncoder(vocabulary, cache_size=0)) if fits else None
            self._reader = (vocabulary, reader)
        return self._reader[1]

    def serving_domain(self) -> Any:
        """The domain the loaded models were trained on (the service's until one loads)."""
        loaded = self.models.get("action_lstm") or self.models.get("aog_lstm")
        return getattr(loaded, "domain", None) or self.domain

    def decoder_choice(self) -> DecoderChoice:
        """What `auto` serves now, from the loaded models' val accuracy."""
        action = self.models.get("action_lstm")
        aog = self.models.get("aog_lstm")
        return choose_decoder(
            action.metrics if action is not None else None,
            aog.metrics if aog is not None else None,
        )

    def resolve(self, decoder: str) -> str:
        """The decoder that answers a request for `decoder` (`auto` picks one)."""
        if decoder != "auto":
            return decoder
        # With no model at all, the Action-LSTM's 503 names the pipeline to run.
        return self.decoder_choice().decoder or "constrained"

    def require_model(self, decoder: str) -> LoadedModel:
        kind = DECODER_MODEL[decoder]
        loaded = self.models.get(kind)
        if loaded is None:
            raise NoActiveModel(kind)
        return loaded

    # --- answering ---------------------------------------------------------------------------

    async def plan(self, decoder: str, item: PlanItem) -> dict[str, Any]:
        return await self.batcher.submit(decoder, item)

    async def plan_many(self, decoder: str, items: Sequence[PlanItem]) -> list[dict[str, Any]]:
        """Answers for a list the caller holds (POST /plan/batch): in chunks of
        `bulk_batch_size`, shared between the planner processes and this one's forward
        thread when there are any (app.plan_workers); the same answers either way."""
        size = self.bulk_batch_size
        if not self.workers.ready():
            return await self.batcher.submit_many(decoder, items)
        chunks = [list(items[start : start + size]) for start in range(0, len(items), size)]
        parts = await asyncio.gather(*(self._plan_chunk(decoder, chunk) for chunk in chunks))
        return [answer for part in parts for answer in part]

    def reading(self, size: int) -> contextlib.AbstractAsyncContextManager[None]:
        """Around reading the `size` items of a POST /plan/batch while its first chunks plan.
        The first batch of a chunk or more starts the planner processes (it plans here
        meanwhile)."""
        if self.workers.count and size >= self.bulk_batch_size:
            self.workers.start()
        return self.workers.reading()

    async def _plan_chunk(self, decoder: str, items: list[PlanItem]) -> list[dict[str, Any]]:
        local = functools.partial(self.batcher.submit_many, decoder, items)
        if not all(type(item.scene) is SceneRows for item in items):
            return await local()  # a worker takes rows; the rare other form plans here
        return await self.workers.run(local, functools.partial(self._plan_in, decoder, items))

    async def _plan_in(
        self, decoder: str, items: list[PlanItem], worker: PlanWorker
    ) -> list[dict[str, Any]]:
        """`items` planned by `worker`, with the models `_run_batch` would use now."""
        action, aog, model = self._active(decoder)
        domain, action_model, aog_model = self._planner_models(action, aog)
        models = self._model_set
        if models is None or models.models != (action_model, aog_model):
            # Serialising the models takes a few ms: once a set, off the event loop.
            models = await asyncio.to_thread(self._models_sent, domain, action_model, aog_model)
        rows = [(item.task, item.scene.placed, item.scene.agent) for item in items]  # type: ignore[union-attr]
        return await worker.plan(models, decoder, model, rows, self.torch_threads)

    def _models_sent(self, domain: Any, action_model: Any, aog_model: Any) -> ModelSet:
        """The planner's models as the workers get them: checkpoint bytes, made once a set
        (the set holds its models, so comparing them is comparing identities)."""
        from ml.checkpoint import checkpoint_bytes  # torch's serialiser, only once bulk runs

        with self._model_set_lock:
            models = (action_model, aog_model)
            if self._model_set is None or self._model_set.models != models:
                blobs = tuple(
                    None if model is None else checkpoint_bytes(model, domain=domain)
                    for model in models
                )
                self._model_set = ModelSet.of(models, blobs)  # type: ignore[arg-type]
            return self._model_set

    def _planner_models(
        self, action: LoadedModel | None, aog: LoadedModel | None
    ) -> tuple[Any, Any, Any]:
        """(domain, Action-LSTM, AOG-LSTM) a planner for these loaded models plans with."""
        domain = getattr(action or aog, "domain", None) or self.domain
        if (
            action is not None
            and aog is not None
            and getattr(aog, "domain", None)
            not in (
                None,
                domain,
            )
        ):
            aog = None  # trained on another version of the domain: not mixed with the other
        return domain, action.model if action else None, aog.model if aog else None

    def _planner_for(self, action: LoadedModel | None, aog: LoadedModel | None) -> Any:
        from ml.planner import Planner  # torch is imported only when a plan is first asked for

        domain, action_model, aog_model = self._planner_models(action, aog)
        planner = self._planner
        if planner is None or (planner.action_model, planner.aog_model) != (
            action_model,
            aog_model,
        ):
            planner = self._planner = Planner(
                domain, action_model=action_model, aog_model=aog_model
            )
        return planner

    def _run_batch(self, decoder: str, items: list[PlanItem]) -> list[dict[str, Any]]:
        """One forward pass for `items` (runs in the batcher's worker thread)."""
        action, aog, model = self._active(decoder)
        planner = self._planner_for(action, aog)
        results = planner.plan_batch(
            [(item.task, item.scene) for item in items], decoder=decoder, threads=self.torch_threads
        )
        return plan_answers(results, decoder, model)

    def _active(self, decoder: str) -> tuple[LoadedModel | None, LoadedModel | None, dict]:
        """Both loaded models, read once (a model activated during a pass serves the next
        one), and the reference the answers give: the decoder's kind and its version. A 503
        when that kind has none."""
        kind = DECODER_MODEL[decoder]
        action = self.models.get("action_lstm")
        aog = self.models.get("aog_lstm")
        loaded = action if kind == "action_lstm" else aog
        if loaded is None:
            raise NoActiveModel(kind)
        return action, aog, {"kind": kind, "version": int(loaded.version)}
