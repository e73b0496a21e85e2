"""One JSON error shape for every failure the API reports, and the handlers that produce it.

    {"error": {"code": "invalid_request", "message": "...",
               "fields": [{"loc": ["body", "task"], "msg": "...", "allowed": [...]}],
               "detail": {...}}}

Handlers turn FastAPI's HTTPException and RequestValidationError, our ApiError, and the
domain's ValueErrors raised inside a handler into that shape. Anything else is a bug: it is
logged with its traceback and the client gets a 500 with a request id, never the traceback.
"""

from __future__ import annotations

import logging
import re
import uuid
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.storage.errors import Conflict, InvalidInput, NotFound
from ml.domain.errors import ChoiceError, PlanError, SceneError

log = logging.getLogger("app.errors")

CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    409: "conflict",
    413: "payload_too_large",
    415: "unsupported_media_type",
    422: "invalid_request",
    429: "too_many_requests",
    503: "unavailable",
}


class ApiError(Exception):
    """An error a client can cause or needs to act on; rendered as the JSON error shape."""

    def __init__(
        self,
        status: int,
        message: str,
        *,
        code: str | None = None,
        fields: list[dict[str, Any]] | None = None,
        detail: dict[str, Any] | None = None,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status, self.message = status, message
        self.code = code or CODES.get(status, "error")
        self.fields, self.detail, self.headers = fields or [], detail, headers

    def body(self) -> dict[str, Any]:
        error: dict[str, Any] = {"code": self.code, "message": self.message, "fields": self.fields}
        if self.detail is not None:
            error["detail"] = self.detail
        return {"error": error}


def field(loc: list[str | int], msg: str, allowed: list[str] | None = None) -> dict[str, Any]:
    item: dict[str, Any] = {"loc": loc, "msg": msg}
    if allowed is not None:
        item["allowed"] = list(allowed)
    return item


def where(loc: list[str | int]) -> str:
    """["body", "scene", "objects", 0, "class"] -> "scene.objects[0].class"."""
    text = ""
    for part in loc:
        if part in ("body",) and not text:
            continue
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text


def invalid(loc: list[str | int], msg: str, allowed: list[str] | None = None) -> ApiError:
    """A 422 about one field."""
    where_ = where(loc)
    return ApiError(422, f"{where_}: {msg}" if where_ else msg, fields=[field(loc, msg, allowed)])


_PATH_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def path_to_loc(path: str) -> list[str | int]:
    """`objects[2].attributes.content` -> ["objects", 2, "attributes", "content"]."""
    loc: list[str | int] = []
    for name, index in _PATH_PART.findall(path):
        loc.append(int(index) if index else name)
    return loc


def scene_error(exc: SceneError, prefix: list[str | int]) -> ApiError:
    """ml.domain.scene's message, with the field it names as a location under `prefix`."""
    return invalid(prefix + path_to_loc(exc.path), exc.problem, exc.allowed)


def _allowed_from_pydantic(error: dict[str, Any]) -> list[str] | None:
    ctx = error.get("ctx") or {}
    expected = ctx.get("expected")
    if error.get("type") in ("literal_error", "enum") and isinstance(expected, str):
        # pydantic writes "'a', 'b' or 'c'"
        return re.findall(r"'([^']*)'", expected)
    return None


def validation_fields(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    fields = []
    for error in errors:
        loc = [p if isinstance(p, int) else str(p) for p in error.get("loc", ())]
        fields.append(field(loc, str(error.get("msg", "invalid")), _allowed_from_pydantic(error)))
    return fields


def summarize(fields: list[dict[str, Any]]) -> str:
    first = fields[0]
    where_ = where(first["loc"])
    text = f"{where_}: {first['msg']}" if where_ else first["msg"]
    if first.get("allowed"):
        text += f" (allowed: {', '.join(first['allowed'])})"
    if len(fields) > 1:
        text += f" (and {len(fields) - 1} more)"
    return text


def _respond(error: ApiError) -> JSONResponse:
    return JSONResponse(error.body(), status_code=error.status, headers=error.headers)


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(_request: Request, exc: ApiError) -> JSONResponse:
        return _respond(exc)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        message = exc.detail if isinstance(exc.detail, str) else CODES.get(exc.status_code, "")
        detail = exc.detail if isinstance(exc.detail, dict) else None
        headers = getattr(exc, "headers", None)
        return _respond(ApiError(exc.status_code, message, detail=detail, headers=headers))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        fields = validation_fields(list(exc.errors()))
        message = summarize(fields) if fields else "invalid request"
        content_type = request.headers.get("content-type", "")
        if any(f["loc"] == ["body"] for f in fields) and "json" not in content_type:
            # `curl -d` sends a form type: say what the API expects instead of "not a dict".
            message += f"; send JSON with 'Content-Type: application/json' (got {content_type!r})"
        return _respond(ApiError(422, message, fields=fields))

    @app.exception_handler(SceneError)
    async def _scene_error(_request: Request, exc: SceneError) -> JSONResponse:
        return _respond(scene_error(exc, ["body", "scene"]))

    @app.exception_handler(ChoiceError)
    async def _choice_error(_request: Request, exc: ChoiceError) -> JSONResponse:
        return _respond(invalid(["body", "choices"], str(exc)))

    @app.exception_handler(PlanError)
    async def _plan_error(_request: Request, exc: PlanError) -> JSONResponse:
        return _respond(invalid(["body", "plan"], str(exc)))

    @app.exception_handler(NotFound)
    async def _not_found(_request: Request, exc: NotFound) -> JSONResponse:
        return _respond(ApiError(404, str(exc), detail={"entity": exc.entity, "key": exc.key}))

    @app.exception_handler(Conflict)
    async def _conflict(_request: Request, exc: Conflict) -> JSONResponse:
        # `current` is the row as it is now, so the client can show what changed.
        return _respond(ApiError(409, exc.message, detail={"current": exc.current}))

    @app.exception_handler(InvalidInput)
    async def _invalid_input(_request: Request, exc: InvalidInput) -> JSONResponse:
        return _respond(invalid(["body", *path_to_loc(exc.path)], exc.problem, exc.allowed))

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        request_id = uuid.uuid4().hex[:12]
        log.error(
            "unhandled error %s on %s %s",
            request_id,
            request.method,
            request.url.path,
            exc_info=exc,
        )
        return _respond(
            ApiError(
                500,
                f"internal error (request id {request_id}); the server log has the details",
                code="internal_error",
            )
        )
