"""RFC 9457 problem details: one model, one exception, handlers for every error path.

Every error the service answers is `application/problem+json` with a `detail` a person can act
on and a stable `code` that clients switch on. FastAPI's request-validation errors (its default
422 body) and Starlette's 404 / 405 are rewritten into the same shape.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Mapping
from http import HTTPStatus
from typing import Any

from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from redis.exceptions import ConnectionError as RedisConnectionError
from redis.exceptions import TimeoutError as RedisTimeoutError
from starlette.exceptions import HTTPException as StarletteHTTPException

from jobs.problems import TYPE_BASE, problem_body

log = logging.getLogger(__name__)

PROBLEM_JSON = "application/problem+json"


class FieldError(BaseModel):
    loc: list[str | int] = Field(description='Where in the request: e.g. ["body", "goals", 0].')
    msg: str = Field(description="What is wrong with it.")
    type: str = Field(description="Machine-readable error type.")


class Problem(BaseModel):
    """An RFC 9457 problem detail."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={
            "examples": [
                {
                    "type": TYPE_BASE + "unreachable_goal",
                    "title": "Unprocessable Content",
                    "status": 422,
                    "code": "unreachable_goal",
                    "detail": "goals[0]: right_wrist at [2.0, 1.0, 1.5] is 0.12 m inside an "
                    "obstacle",
                    "field": "goals[0].position",
                }
            ]
        },
    )

    type: str = Field("about:blank", description="URI naming the problem type.")
    title: str = Field(description="Short summary of the problem type (the HTTP reason).")
    status: int = Field(description="The HTTP status code.")
    detail: str = Field(description="What went wrong, for a person, with how to fix it.")
    code: str = Field(description="Stable machine-readable code, e.g. `file_too_large`.")
    instance: str | None = Field(None, description="The request path.")
    field: str | None = Field(None, description="The request field at fault, if one is.")
    errors: list[FieldError] | None = Field(
        None, description="Every field error of a request that failed validation."
    )


class ProblemError(Exception):
    """Raise anywhere in a route; becomes a problem+json response."""

    def __init__(
        self,
        status: int,
        code: str,
        detail: str,
        *,
        field: str | None = None,
        headers: dict[str, str] | None = None,
        **extra: Any,
    ) -> None:
        super().__init__(detail)
        self.status, self.code, self.detail, self.field = status, code, detail, field
        self.headers = headers or {}
        self.extra = extra


def problem_response(
    status: int,
    code: str,
    detail: str,
    instance: str | None = None,
    headers: Mapping[str, str] | None = None,
    **extra: Any,
) -> JSONResponse:
    return JSONResponse(
        problem_body(status, code, detail, instance=instance, **extra),
        status_code=status,
        media_type=PROBLEM_JSON,
        headers=headers,
    )


def _loc_str(loc: tuple | list) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_STATUS_CODES = {
    404: "not_found",
    405: "method_not_allowed",
    406: "not_acceptable",
    409: "conflict",
    410: "gone",
    413: "payload_too_large",
    415: "unsupported_media_type",
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    429: "too_many_requests",
}


async def _problem_error(request: Request, exc: ProblemError) -> JSONResponse:
    return problem_response(
        exc.status,
        exc.code,
        exc.detail,
        request.url.path,
        headers=exc.headers,
        field=exc.field,
        **exc.extra,
    )


async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
    errors = []
    for e in exc.errors():
        full = list(e.get("loc", ()))
        loc = full[1:] if full[:1] == ["body"] and len(full) > 1 else full
        errors.append(
            {
                "loc": list(e.get("loc", ())),
                "msg": e.get("msg", ""),
                "type": e.get("type", "value_error"),
                "_path": _loc_str(loc),
            }
        )
    parts = [f"{e['_path']}: {e['msg']}" if e["_path"] else e["msg"] for e in errors[:5]]
    more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
    detail = "; ".join(parts) + more if parts else "the request is not valid"
    field = errors[0]["_path"] if errors else None
    for e in errors:
        del e["_path"]
    return problem_response(
        422, "validation_error", detail, request.url.path, field=field, errors=errors
    )


async def _http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
    status = exc.status_code
    detail = exc.detail if isinstance(exc.detail, str) else HTTPStatus(status).phrase
    headers = dict(exc.headers or {})
    if status == 404 and request.url.path.startswith("/v1/"):
        # an API path asked with a method it does not take reaches the web client's mount at
        # /, which answers 404: the API's answer is 405
        allowed = _allowed_methods(request)
        if allowed and request.method not in allowed:
            status = 405
    if status == 404 and detail == "Not Found":
        detail = f"nothing at {request.url.path}; the API lives under /v1 (see /docs)"
    elif status == 400 and detail == "There was an error parsing the body":
        detail = "the request body could not be parsed: send JSON, UTF-8 encoded"
    elif status == 405:
        allowed = _allowed_methods(request)
        if allowed:  # the API's own methods (the web client's mount says GET, HEAD)
            headers["Allow"] = ", ".join(allowed)
        detail = f"{request.method} is not allowed on {request.url.path}" + (
            f"; it takes {', '.join(allowed)}" if allowed else ""
        )
    code = _STATUS_CODES.get(status, "http_error")
    return problem_response(status, code, detail, request.url.path, headers=headers)


def _allowed_methods(request: Request) -> list[str]:
    """The methods the API takes on this path, from its OpenAPI paths (HEAD with GET, as
    Starlette serves it); empty if the path is not one of the API's."""
    app = request.app
    table = getattr(app.state, "allow_table", None)
    if table is None:
        table = []
        for template, ops in app.openapi().get("paths", {}).items():
            rx = re.compile("^" + re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template)) + "$")
            methods = {m.upper() for m in ops}
            table.append((rx, sorted(methods | ({"HEAD"} if "GET" in methods else set()))))
        app.state.allow_table = table
    for rx, methods in table:
        if rx.match(request.url.path):
            return methods
    return []


async def _redis_down(request: Request, exc: Exception) -> JSONResponse:
    log.warning("Redis error on %s %s: %s", request.method, request.url.path, exc)
    return problem_response(
        503,
        "redis_unavailable",
        f"the job store (Redis) does not answer: {exc}",
        request.url.path,
        headers={"Retry-After": "5"},
    )


async def _unhandled(request: Request, exc: Exception) -> JSONResponse:
    log.exception("unhandled error on %s %s", request.method, request.url.path)
    return problem_response(
        500,
        "internal_error",
        "the server failed to answer this request; it has been logged",
        request.url.path,
    )


class ClientGone:
    """ASGI middleware: a client that went away mid-stream is not an error. FastAPI's SSE
    keep-alive task can raise anyio's BrokenResourceError / ClosedResourceError (in an
    exception group) when the client disconnects (fastapi discussion #15725); once the
    response has started there is nobody to answer, so it is dropped, not logged as a 500."""

    def __init__(self, app) -> None:
        self.app = app

    async def __call__(self, scope, receive, send):
        started = False

        async def tracking_send(message):
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
            await send(message)

        try:
            await self.app(scope, receive, tracking_send)
        except BaseExceptionGroup as group:
            import anyio

            gone = (anyio.BrokenResourceError, anyio.ClosedResourceError)
            _, rest = group.split(gone)
            if not started or rest is not None:
                raise
            log.debug("client left %s mid-stream", scope.get("path"))


def install(app) -> None:
    app.add_middleware(ClientGone)
    app.add_exception_handler(ProblemError, _problem_error)
    app.add_exception_handler(RequestValidationError, _validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(RedisConnectionError, _redis_down)
    app.add_exception_handler(RedisTimeoutError, _redis_down)
    app.add_exception_handler(Exception, _unhandled)


_DESCRIPTIONS = {
    400: "Bad request: a body that cannot be parsed (not UTF-8 JSON, a broken multipart).",
    401: "No API key (`Authorization: Bearer <key>`); this service has keys configured.",
    403: "The API key is not valid here, or the resource may not be changed with it (a shared "
    "sample scene).",
    404: "No such resource (or it belongs to another key).",
    405: "Method not allowed.",
    409: "Conflict with the resource's state (e.g. results of a job that has not succeeded, "
    "a scene that is still processing).",
    410: "Gone: the job finished longer ago than the result TTL.",
    413: "Upload larger than the limit, or a scene with too many triangles.",
    415: "Unsupported media type or scene file format.",
    422: "The request is not valid: the detail names the field and the reason.",
    429: "A per-key limit (jobs in flight, uploads per hour) is reached; see Retry-After.",
    503: "Not ready / overloaded (no Redis, no worker, or the queue is full); see Retry-After.",
}


def responses(*codes: int, **descriptions: str) -> dict[int | str, dict[str, Any]]:
    """OpenAPI `responses` entries for problem+json errors."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        out[code] = {
            "description": descriptions.get(f"d{code}", _DESCRIPTIONS[code]),
            "content": {PROBLEM_JSON: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
    return out
