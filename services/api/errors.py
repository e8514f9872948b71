"""Errors as RFC 9457 problem+json, from one table (after titiler's ``DEFAULT_STATUS_CODES``).

:data:`ERROR_STATUS` maps every exception class the API can meet -- covpath's domain errors, the
service's own, validation errors and Redis outages -- to an HTTP status; the most specific class in an
exception's MRO wins. Errors that a worker recorded (a failed job, a cached planning error) carry the
core's ``code`` and get their status from the same table through :data:`CODE_STATUS`.

Every problem has ``type``, ``title``, ``status``, ``detail`` and ``instance``, plus the extensions
``code``, ``field`` (a dotted path into the request, e.g. ``start.agl``) and ``reason``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import pydantic
import redis.exceptions
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from kombu.exceptions import OperationalError as KombuOperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from covpath.errors import (
    CovpathError,
    InfeasiblePosition,
    InputTooLarge,
    InvalidInput,
    MapNotReady,
    NoFeasiblePath,
    NotFound,
    OutsideArea,
    Unavailable,
)
from services.cache import is_full

log = logging.getLogger("covpath.api")

PROBLEM_JSON = "application/problem+json"
MAX_ERRORS = 100
"""Problems listed in one answer (``errors``); ``errors_total`` says how many there were beyond."""
OGC_EXC = "http://www.opengis.net/def/exceptions/ogcapi-processes-1/1.0/"


class ServiceError(Exception):
    """An error of the HTTP layer itself (not of covpath's core)."""

    code = "service-error"
    title = "Service error"
    type_uri: str | None = None

    def __init__(self, reason: str, field: str | None = None, retry_after: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.field = field
        self.retry_after = retry_after
        """Seconds after which a retry may succeed (the ``Retry-After`` header)."""


class MissingApiKey(ServiceError):
    code, title = "missing-api-key", "An API key is required"


class InvalidApiKey(ServiceError):
    code, title = "invalid-api-key", "The API key is not valid"


class BodyTooLarge(ServiceError):
    code, title = "body-too-large", "Request body too large"


class MalformedBody(ServiceError):
    code, title = "malformed-body", "Malformed request body"


class NoSuchJob(ServiceError):
    code, title, type_uri = "no-such-job", "No such job", OGC_EXC + "no-such-job"


class ResultNotReady(ServiceError):
    code, title, type_uri = "result-not-ready", "The job has no result yet", OGC_EXC + "result-not-ready"


class ServiceUnavailable(ServiceError):
    code, title = "service-unavailable", "Service temporarily unavailable"


class RedisFull(ServiceUnavailable):
    """Redis at ``maxmemory`` refused a write the request needed, even after room was made."""


class TooManyRequests(ServiceError):
    code, title = "too-many-requests", "Too many requests"


class IdempotencyKeyReused(ServiceError):
    code, title = "idempotency-key-reused", "The Idempotency-Key was used for another request"


class InternalError(ServiceError):
    code, title = "internal-error", "Internal error"


ERROR_STATUS: dict[type[BaseException], int] = {
    # covpath's domain errors
    InputTooLarge: 413,
    OutsideArea: 422,
    InfeasiblePosition: 422,
    InvalidInput: 422,
    NoFeasiblePath: 422,
    NotFound: 404,
    MapNotReady: 409,
    Unavailable: 501,
    CovpathError: 400,
    # the service's own
    MissingApiKey: 401,
    InvalidApiKey: 403,
    BodyTooLarge: 413,
    MalformedBody: 400,
    NoSuchJob: 404,
    ResultNotReady: 404,
    ServiceUnavailable: 503,
    TooManyRequests: 429,
    IdempotencyKeyReused: 422,
    InternalError: 500,
    # validation and infrastructure
    RequestValidationError: 422,
    pydantic.ValidationError: 422,
    redis.exceptions.ConnectionError: 503,
    redis.exceptions.TimeoutError: 503,
    redis.exceptions.OutOfMemoryError: 503,  # Redis at maxmemory refuses writes: retry when it frees
    redis.exceptions.ResponseError: 500,  # but 503 when it is Redis refusing a script's write: is_full
    KombuOperationalError: 503,
    ConnectionError: 503,
}
"""Exception class -> HTTP status. The only place where statuses of errors are decided."""

_TITLES: dict[type[BaseException], str] = {
    InputTooLarge: "Input too large",
    OutsideArea: "Position outside the map",
    InfeasiblePosition: "Infeasible position",
    InvalidInput: "Invalid input",
    NoFeasiblePath: "No feasible path",
    NotFound: "Not found",
    MapNotReady: "Map not ready",
    Unavailable: "Not available on this server",
    CovpathError: "Bad request",
    RequestValidationError: "Invalid request",
    pydantic.ValidationError: "Invalid request",
}

CODE_STATUS: dict[str, tuple[int, str]] = {
    cls.code: (status, getattr(cls, "title", None) or _TITLES.get(cls, "Error"))
    for cls, status in ERROR_STATUS.items()
    if isinstance(getattr(cls, "code", None), str)
}
CODE_STATUS.setdefault("internal-error", (500, "Internal error"))


def status_of(exc: BaseException) -> int:
    """The HTTP status of ``exc`` from :data:`ERROR_STATUS` (500 when no class matches)."""
    if is_full(exc):
        return 503
    for cls in type(exc).__mro__:
        if cls in ERROR_STATUS:
            return ERROR_STATUS[cls]
    return 500


def problem(
    status: int, title: str, code: str, *, detail: str | None = None, field: str | None = None,
    reason: str | None = None, instance: str | None = None, type_uri: str | None = None,
    retry_after: float | None = None, **extra: Any,
) -> JSONResponse:
    """A problem+json response."""
    body: dict[str, Any] = {
        "type": type_uri or f"urn:covpath:problem:{code}",
        "title": title,
        "status": status,
        "detail": detail or reason or title,
        "code": code,
        "field": field,
        "reason": reason or detail or title,
    }
    if instance:
        body["instance"] = instance
    body.update(extra)
    headers = None
    if retry_after is not None or status == 503:
        headers = {"Retry-After": str(max(1, math.ceil(retry_after or 1)))}
    return JSONResponse(body, status_code=status, media_type=PROBLEM_JSON, headers=headers)


def problem_from_record(err: dict[str, Any], instance: str | None = None) -> JSONResponse:
    """The problem of an error a worker recorded (``{"code", "field", "reason", "detail"}``)."""
    status, title = CODE_STATUS.get(err.get("code", ""), (500, "Internal error"))
    return problem(status, title, err.get("code", "internal-error"), detail=err.get("detail"),
                   field=err.get("field"), reason=err.get("reason"), instance=instance)


def _field_of(loc: tuple | list) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "form"):
        parts = parts[1:]
    return ".".join(parts) or "body"


def _item(e: dict[str, Any]) -> dict[str, str]:
    """``{"field", "reason"}`` of one pydantic error (covpath's own carry the field in ``ctx``)."""
    loc = list(e.get("loc", ()))
    ctx = e.get("ctx") or {}
    if e.get("type") == "covpath" and "field" in ctx:
        return {"field": _field_of([*loc, *str(ctx["field"]).split(".")]) if loc else str(ctx["field"]),
                "reason": str(ctx.get("reason", e.get("msg", "")))}
    return {"field": _field_of(loc), "reason": e.get("msg", "")}


def problem_of(exc: BaseException, instance: str | None = None) -> JSONResponse:
    """The problem response of any exception, through the table."""
    status = status_of(exc)
    if isinstance(exc, RequestValidationError | pydantic.ValidationError):
        errs = list(exc.errors())
        if any(e.get("type") == "json_invalid" for e in errs):
            e0 = next(e for e in errs if e.get("type") == "json_invalid")
            reason = f"not valid JSON: {e0.get('ctx', {}).get('error', e0.get('msg'))}"
            return problem(400, MalformedBody.title, MalformedBody.code, field="body", reason=reason,
                           instance=instance)
        items = [_item(e) for e in errs[:MAX_ERRORS]]
        first = items[0] if items else {"field": "body", "reason": "invalid"}
        more = {"errors_total": len(errs)} if len(errs) > MAX_ERRORS else {}
        return problem(status, "Invalid request", "invalid-request", field=first["field"],
                       reason=first["reason"], detail=f"{first['field']}: {first['reason']}",
                       instance=instance, errors=items, **more)
    if isinstance(exc, CovpathError | ServiceError):
        title = getattr(exc, "title", None) if isinstance(exc, ServiceError) else None
        if title is None:
            title = next((_TITLES[c] for c in type(exc).__mro__ if c in _TITLES), "Error")
        extra = {}
        problems = getattr(exc, "problems", ())
        if len(problems) > 1:  # an input checked as a whole: every problem found
            extra["errors"] = [{"field": f, "reason": r} for f, r in problems]
        return problem(status, title, exc.code, detail=str(exc), field=exc.field, reason=exc.reason,
                       instance=instance, type_uri=getattr(exc, "type_uri", None),
                       retry_after=getattr(exc, "retry_after", None), **extra)
    if is_full(exc):
        return problem(503, ServiceUnavailable.title, ServiceUnavailable.code, instance=instance,
                       reason="Redis is full (maxmemory) and refuses new writes; retry shortly")
    if status == 503:
        return problem(503, ServiceUnavailable.title, ServiceUnavailable.code, instance=instance,
                       reason=f"a backing service is unavailable ({type(exc).__name__}); retry shortly")
    log.error("unhandled error on %s", instance, exc_info=exc)
    return problem(500, InternalError.title, InternalError.code, instance=instance,
                   reason=f"{type(exc).__name__}; see the API log")


def _unparsable(cause: BaseException) -> str:
    """Why a request body could not be parsed at all, for the client."""
    if isinstance(cause, UnicodeDecodeError):
        return f"not valid UTF-8 (byte {cause.start}); JSON bodies are UTF-8"
    if isinstance(cause, RecursionError):
        return "nested too deeply to parse"
    if isinstance(cause, ValueError) and "digits" in str(cause):
        return "a number has too many digits"
    return f"cannot be parsed: {type(cause).__name__}"


def install(app: FastAPI) -> None:
    """Install the handlers: every error leaves the API as problem+json."""

    async def handle(request: Request, exc: Exception) -> JSONResponse:
        return problem_of(exc, instance=request.url.path)

    async def handle_http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and exc.__cause__ is not None:  # FastAPI could not parse the body
            return problem(400, MalformedBody.title, MalformedBody.code, field="body",
                           reason=_unparsable(exc.__cause__), instance=request.url.path)
        code = {404: "not-found", 405: "method-not-allowed"}.get(exc.status_code, "http-error")
        resp = problem(exc.status_code, str(exc.detail), code, instance=request.url.path,
                       reason=str(exc.detail))
        resp.headers.update(exc.headers or {})
        if exc.status_code == 405:  # Allow (RFC 9110 15.5.6): every method some route takes on this path
            from starlette.routing import Match

            allowed = [m for m in ("GET", "POST", "PUT", "PATCH", "DELETE")
                       if any(r.matches({**request.scope, "method": m})[0] == Match.FULL
                              for r in request.app.routes)]
            if allowed:
                resp.headers["Allow"] = ", ".join(allowed)
        return resp

    for cls in ERROR_STATUS:
        app.add_exception_handler(cls, handle)
    app.add_exception_handler(StarletteHTTPException, handle_http)
    app.add_exception_handler(Exception, handle)
