"""POST /plan and POST /plan/batch: a plan for a task in a scene, from the active model.

The contract is docs/api.md's: the request names a task and a scene (spec §2), the
response the plan with each step's probability, whether it is a valid parse of the task's AOG,
the decoder and the model version that answered. Concurrent requests share forward passes
(app.batching); /plan/batch runs its items in full batches and reports per-item errors.
POST /plan/validate checks a /plan body without planning (and without a model).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
from collections.abc import Awaitable, Callable, Coroutine, Sequence
from typing import Any, Literal

import orjson
from fastapi import APIRouter, Depends, HTTPException, Request, Response
from fastapi.routing import APIRoute
from pydantic import BaseModel, ValidationError
from pydantic_core import to_json

from app.deps import PlannerDep, SettingsDep, require_scope
from app.errors import ApiError, invalid, summarize, validation_fields
from app.gc_tuning import paused
from app.plan_batch_body import decode_batch
from app.planning import NoActiveModel, PlanItem
from app.schemas import (
    PLAN_BATCH_LIMIT,
    ErrorResponse,
    PlanBatchRequest,
    PlanBatchResponse,
    PlanItemError,
    PlanRequest,
    PlanResponse,
)

router = APIRouter(tags=["plan"], dependencies=[Depends(require_scope("plan"))])

ERRORS: dict[int | str, dict[str, Any]] = {
    422: {
        "model": ErrorResponse,
        "description": "Invalid request: the body names the field and the allowed values "
        "(unknown task, class, attribute or value; a duplicate class; a bbox outside the image).",
    },
    503: {"model": ErrorResponse, "description": "No active model: the body names the job to run."},
}


class JSONBodyRoute(APIRoute):
    """A route whose common request, a JSON body its `prepare` takes, is answered without
    FastAPI's request handling (its body sniffing and dependency solving cost about as much
    CPU as a fifth of a plan); the route's own dependencies (the key check) still run first,
    as FastAPI would run them. Any other request (another content type, a body orjson refuses
    or `prepare` does not take) goes through FastAPI's handler, which gives the same errors in
    the same order as ever (auth, then the body's 422). A route may read the bytes itself
    first (`prepare_body`: POST /plan/batch's typed decoder)."""

    # Whether the body's parse and the answer run with the cyclic collector paused (a bulk
    # body: app.gc_tuning.paused says why).
    bulk = False

    def prepare(self, request: Request, parsed: Any) -> Callable[[], Awaitable[Response]] | None:
        """The answer to a parsed body, to be awaited once the key check passed; None (or an
        exception) leaves the request to FastAPI's handler."""
        raise NotImplementedError

    def prepare_body(
        self, request: Request, body: bytes
    ) -> Callable[[], Awaitable[Response]] | None:
        """`prepare` of the body as orjson parses it; a route may read the bytes otherwise."""
        # orjson: what it parses, json parses to the same values where the schemas accept
        # them (it refuses NaN, which they refuse too); where it reads a value otherwise (an
        # integer past 64 bits, as a float), the checks turn it into that float anyway: the
        # same answers and errors (tests/test_plan_plain.py).
        return self.prepare(request, orjson.loads(body))

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        general = super().get_route_handler()
        # The router's dependencies: each a `check(request)` (app.deps.require_scope).
        checks = [d.dependency for d in self.dependencies]

        async def handler(request: Request) -> Response:
            if request.headers.get("content-type") != "application/json":
                return await general(request)
            try:
                body = await request.body()
            except HTTPException:  # the body over the size limit: as FastAPI passes it on
                raise
            except Exception:  # noqa: BLE001 - FastAPI's handler says what is wrong, as ever
                return await general(request)
            # Paused once the body is here: a slow client does not hold the collector off.
            with paused() if self.bulk else contextlib.nullcontext():
                return await short(request, body)

        async def short(request: Request, body: bytes) -> Response:
            try:
                answer = self.prepare_body(request, body)
            except HTTPException:
                raise
            except Exception:  # noqa: BLE001 - FastAPI's handler says what is wrong, as ever
                return await general(request)
            if answer is None:
                return await general(request)
            for check in checks:
                await check(request)
            return await answer()

        return handler


class PlanRoute(JSONBodyRoute):
    """POST /plan's route: a body that is a valid PlanRequest, most often in the plain form
    that `PlanService.plain_item` reads in one pass, is answered on the short path."""

    def prepare(self, request: Request, parsed: Any) -> Callable[[], Awaitable[Response]]:
        planner = request.app.state.planner
        plain = planner.plain_item(parsed)
        if plain is not None:
            return functools.partial(self.answer_plain, *plain, planner)
        return functools.partial(self.answer, PlanRequest.model_validate(parsed), planner)

    async def answer(self, body: PlanRequest, planner: Any) -> Response:
        return await _answer(body, planner)

    async def answer_plain(self, item: PlanItem, decoder: str, planner: Any) -> Response:
        return await _answer_item(item, decoder, planner)


async def plan(body: PlanRequest, planner: PlannerDep) -> Response:
    """Plan one task in one scene with the active model."""
    return await _answer(body, planner)


async def _answer(body: PlanRequest, planner: Any) -> Response:
    item = planner.validate(body)
    return await _answer_item(item, planner.resolve(body.decoder), planner)


async def _answer_item(item: PlanItem, decoder: str, planner: Any) -> Response:
    planner.require_model(decoder)  # 503 naming the job to run
    # Built to PlanResponse's shape (tests hold it to it): serialised without validating again.
    return Response(to_json(await planner.plan(decoder, item)), media_type="application/json")


router.add_api_route(
    "/plan",
    plan,
    methods=["POST"],
    response_model=PlanResponse,
    responses=ERRORS,
    route_class_override=PlanRoute,
)


class PlanValidResponse(BaseModel):
    valid: Literal[True] = True


class PlanValidateRoute(PlanRoute):
    """POST /plan/validate's route: the body read as POST /plan's route reads it (so that its
    cost is /plan's without the plan), then `{"valid": true}`."""

    async def answer(self, body: PlanRequest, planner: Any) -> Response:
        planner.validate(body)
        return Response(VALID, media_type="application/json")

    async def answer_plain(self, item: PlanItem, decoder: str, planner: Any) -> Response:
        return Response(VALID, media_type="application/json")


VALID = b'{"valid":true}'


async def plan_validate(body: PlanRequest, planner: PlannerDep) -> dict[str, bool]:
    """Check a POST /plan body (task, scene, decoder) without planning: `{"valid": true}` or
    the 422 /plan would give. Needs no active model."""
    # A robot can check what its detector produced before it asks for a plan; the serving
    # benchmark uses it as the HTTP floor: the same body, the same auth and validation, no
    # model.
    planner.validate(body)
    return {"valid": True}


router.add_api_route(
    "/plan/validate",
    plan_validate,
    methods=["POST"],
    response_model=PlanValidResponse,
    responses={422: ERRORS[422]},
    route_class_override=PlanValidateRoute,
)


class PlanBatchRoute(JSONBodyRoute):
    """POST /plan/batch's route: a body of the plain shape (`{"requests": [...]}` within the
    limits; a 1,000-scene body parses in about a third of json's CPU) is answered on the
    short path, each item checked as /plan checks it."""

    bulk = True

    def prepare_body(
        self, request: Request, body: bytes
    ) -> Callable[[], Awaitable[Response]] | None:
        # Most bulk bodies are plain from the first item to the last: decoded typed, in one
        # pass (app.plan_batch_body); any other goes the way of `prepare`.
        typed = decode_batch(body)
        if typed is None:
            return super().prepare_body(request, body)
        if not 1 <= len(typed) <= _limit(request):
            return None  # as `prepare` would say of it, without parsing it again
        requests = _Decoded(body, typed)
        return functools.partial(
            _answer_batch, requests, request.app.state.planner, request.app.state.settings
        )

    def prepare(self, request: Request, parsed: Any) -> Callable[[], Awaitable[Response]] | None:
        requests = parsed.get("requests") if type(parsed) is dict and len(parsed) == 1 else None
        if type(requests) is not list or not 1 <= len(requests) <= _limit(request):
            return None
        return functools.partial(
            _answer_batch, requests, request.app.state.planner, request.app.state.settings
        )


def _limit(request: Request) -> int:
    return min(PLAN_BATCH_LIMIT, request.app.state.settings.plan_batch_limit)


class _Decoded(Sequence[Any]):
    """A batch's requests as the typed decoder read them (`typed`), and each as parsed JSON
    (`decoded[index]`) for one that needs the usual reading: the body is parsed for that
    once, on first need."""

    def __init__(self, body: bytes, typed: list[Any]) -> None:
        self.body, self.typed = body, typed
        self._parsed: list[Any] | None = None

    def __len__(self) -> int:
        return len(self.typed)

    def __getitem__(self, index: Any) -> Any:
        if self._parsed is None:
            # orjson takes every body the typed decoder takes (app.plan_batch_body).
            self._parsed = orjson.loads(self.body)["requests"]
        return self._parsed[index]


async def plan_batch(
    body: PlanBatchRequest, planner: PlannerDep, settings: SettingsDep
) -> Response:
    """Plan many (task, scene) requests at once; results in order, an error per bad item."""
    return await _answer_batch(body.requests, planner, settings)


async def _answer_batch(requests: Sequence[Any], planner: Any, settings: Any) -> Response:
    """/plan/batch's answer to `requests` (each as sent, or `_Decoded`)."""
    limit = settings.plan_batch_limit
    if len(requests) > limit:
        raise invalid(
            ["body", "requests"], f"at most {limit} requests per batch, got {len(requests)}"
        )
    results: list[dict[str, Any] | None] = [None] * len(requests)
    chunk = planner.bulk_batch_size
    pending: dict[str, list[tuple[int, PlanItem]]] = {}
    unavailable: dict[str, NoActiveModel] = {}
    running: list[tuple[list[int], asyncio.Future]] = []
    decoders: set[str] = set()  # of the valid items

    def launch(decoder: str) -> None:
        entries = pending.pop(decoder, [])
        if entries:
            task = asyncio.ensure_future(planner.plan_many(decoder, [i for _, i in entries]))
            running.append(([index for index, _ in entries], task))

    typed = requests.typed if type(requests) is _Decoded else None
    async with planner.reading(len(requests)):
        for index in range(len(requests)):
            # Most items are plainly valid: read in one pass, without PlanRequest and Scene.
            if typed is not None:
                plain = planner.typed_item(typed[index])
            else:
                plain = planner.plain_item(requests[index])
            if plain is not None:
                item, decoder = plain
            else:
                raw = requests[index]
                item, decoder, error = _validated(planner, raw, index)
                if error is not None:
                    results[index] = _item_error(index, error)
                    continue
            if decoder not in decoders:
                decoders.add(decoder)
                try:
                    planner.require_model(decoder)
                except NoActiveModel as exc:
                    unavailable[decoder] = exc
            if decoder in unavailable:
                results[index] = _item_error(index, unavailable[decoder])
                continue
            pending.setdefault(decoder, []).append((index, item))
            if len(pending[decoder]) >= chunk:
                # A full chunk plans (in a planner process, or the forward thread: torch
                # releases the GIL in its kernels) while this loop validates the next.
                launch(decoder)
                await asyncio.sleep(0)
        for decoder in list(pending):
            launch(decoder)
    if len(decoders) == 1 and decoders <= unavailable.keys():
        # The whole batch is unanswerable only if no item can be served.
        raise next(iter(unavailable.values()))
    for indices, task in running:
        try:
            answers = await task
        except NoActiveModel as exc:  # deactivated while the batch ran
            if len(decoders) == 1:
                raise
            answers = [_item_error(index, exc) for index in indices]
        for index, answer in zip(indices, answers, strict=True):
            results[index] = answer
    # The results are built to the response model's shape already (tests hold them to it):
    # serialising them as they are costs a tenth of validating 1,000 plans again.
    return Response(to_json({"results": results}), media_type="application/json")


router.add_api_route(
    "/plan/batch",
    plan_batch,
    methods=["POST"],
    response_model=PlanBatchResponse,
    responses=ERRORS,
    route_class_override=PlanBatchRoute,
)


def _validated(planner: Any, raw: Any, index: int) -> tuple[PlanItem | None, str, ApiError | None]:
    """One item of a batch as (item, resolved decoder, None) or (None, "", its 4xx)."""
    prefix: list[str | int] = ["body", "requests", index]
    try:
        request = PlanRequest.model_validate(raw)
        item = planner.validate(request, prefix, scene_dict=raw["scene"])
    except ValidationError as exc:
        fields = validation_fields(
            [{**e, "loc": (*prefix, *e["loc"])} for e in exc.errors(include_url=False)]
        )
        return None, "", ApiError(422, summarize(fields), fields=fields)
    except ApiError as exc:
        return None, "", exc
    return item, planner.resolve(request.decoder), None


def _item_error(index: int, error: ApiError) -> dict[str, Any]:
    # Through the model: the documented shape (absent optional fields as null).
    return PlanItemError.model_validate({"index": index, **error.body()}).model_dump(mode="json")
