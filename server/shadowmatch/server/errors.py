"""The one exception→status map of the server, and the JSON error body every error shares.

Server-only errors extend the core's tree (:mod:`shadowmatch.core.errors`)::

    ShadowMatchError
    ├── InputError
    │   └── BadRequestError            a request that cannot be served (400)
    │       └── FieldError             named fields out of range (422, with ``detail``)
    ├── ArchiveError
    │   └── DatasetNotFoundError       no dataset with that id (404)
    └── HttpError                      errors that only exist over HTTP
        ├── AuthMissingError           401
        ├── AuthInvalidError           403
        ├── RateLimitedError           429 (``retry_after_s``)
        ├── PayloadTooLargeError       413
        ├── UnsupportedMediaTypeError  415
        └── NotReadyError              503

:data:`EXCEPTION_STATUS` maps each class to (status, error code); an exception takes the entry of the
first class of its MRO found in the map.

Error bodies are RFC 9457 problem details (``application/problem+json``): ``type``
(``urn:shadowmatch:problem:CODE``), ``title``, ``status``, ``detail`` (what was wrong and what is valid) and
``instance`` (the request path), with the extension members ``error`` (the short code), ``message`` (the same
text as ``detail``, for clients of the earlier body), ``errors`` (validation errors: one ``{"field",
"message"}`` per invalid field) and ``request_id``.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field, ValidationError
from starlette.exceptions import HTTPException as StarletteHTTPException

from shadowmatch.core.errors import (
    ArchiveError,
    ArchiveSourceError,
    InputError,
    MatchError,
    ObservationError,
    ShadowMatchError,
    TileFormatError,
    TileNotFoundError,
)
from shadowmatch.core.wire import API_KEY_HEADER, RETRY_AFTER_HEADER
from shadowmatch.server.context import get_request_id

__all__ = [
    "EXCEPTION_STATUS",
    "LOGGED",
    "PROBLEM_JSON",
    "AuthInvalidError",
    "AuthMissingError",
    "BadRequestError",
    "DatasetNotFoundError",
    "ErrorBody",
    "FieldError",
    "HttpError",
    "NotReadyError",
    "PayloadTooLargeError",
    "RateLimitedError",
    "UnsupportedMediaTypeError",
    "error_response",
    "field_errors_from_pydantic",
    "install_exception_handlers",
    "status_of",
]

log = logging.getLogger("shadowmatch.server")

PROBLEM_JSON = "application/problem+json"
"""The media type of every error body (RFC 9457)."""
PROBLEM_TYPE = "urn:shadowmatch:problem:"
"""Prefix of the problem ``type`` URI; the error code follows."""


class BadRequestError(InputError):
    """A well-formed request that cannot be served (bad bbox, too many tiles, ambiguous dataset)."""


class FieldError(BadRequestError):
    """One or more request fields out of range; ``detail`` lists ``{"field", "message"}`` entries."""

    def __init__(self, detail: Sequence[dict[str, str]]) -> None:
        self.detail = [dict(d) for d in detail]
        n = len(self.detail)
        parts = "; ".join(f"{d['field']}: {d['message']}" for d in self.detail[:5])
        super().__init__(f"{n} invalid field{'s' if n != 1 else ''}: {parts}")

    @classmethod
    def one(cls, field: str, message: str) -> FieldError:
        return cls([{"field": field, "message": message}])


class DatasetNotFoundError(ArchiveError, KeyError):
    """No dataset with that id is served here."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "dataset not found"


class HttpError(ShadowMatchError):
    """Errors that only exist over HTTP."""


class AuthMissingError(HttpError):
    """An API key is required and the request has none."""


class AuthInvalidError(HttpError):
    """The request's API key is not one of the configured keys."""


class RateLimitedError(HttpError):
    """Too many requests for this key; retry after ``retry_after_s`` seconds."""

    def __init__(self, message: str, retry_after_s: int, state: Any = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s
        self.state = state  # the caller's quota (security.RateState), for the RateLimit-* headers


class PayloadTooLargeError(HttpError):
    """The request body is larger than the limit."""


class UnsupportedMediaTypeError(HttpError):
    """The request body's Content-Type is not one the endpoint reads."""


class NotReadyError(HttpError):
    """The server is not ready to serve (archives unverified or corrupt)."""


EXCEPTION_STATUS: dict[type[BaseException], tuple[int, str]] = {
    FieldError: (422, "validation_error"),
    ObservationError: (422, "unprocessable"),
    BadRequestError: (400, "bad_request"),
    InputError: (400, "bad_request"),
    DatasetNotFoundError: (404, "not_found"),
    TileNotFoundError: (404, "not_found"),
    MatchError: (422, "unprocessable"),
    AuthMissingError: (401, "unauthorized"),
    AuthInvalidError: (403, "forbidden"),
    RateLimitedError: (429, "rate_limited"),
    PayloadTooLargeError: (413, "payload_too_large"),
    UnsupportedMediaTypeError: (415, "unsupported_media_type"),
    NotReadyError: (503, "not_ready"),
    ArchiveSourceError: (503, "archive_unavailable"),
    TileFormatError: (503, "archive_corrupt"),  # a corrupt tile: this server cannot answer it now, another may
    ArchiveError: (500, "archive_error"),
    ShadowMatchError: (500, "internal_error"),
}
"""THE exception→(HTTP status, error code) map. Lookup walks the exception's MRO."""

_HTTP_CODES = {
    400: "bad_request", 401: "unauthorized", 403: "forbidden", 404: "not_found", 405: "method_not_allowed",
    406: "not_acceptable", 408: "request_timeout", 413: "payload_too_large", 414: "uri_too_long", 415: "unsupported_media_type", 422: "validation_error",
    429: "rate_limited", 500: "internal_error", 503: "not_ready",
}


def status_of(exc: BaseException) -> tuple[int, str]:
    """(status, error code) for an exception, from :data:`EXCEPTION_STATUS` (500 if none matches)."""
    for cls in type(exc).__mro__:
        hit = EXCEPTION_STATUS.get(cls)
        if hit is not None:
            return hit
    return 500, "internal_error"


class FieldProblem(BaseModel):
    field: str = Field(description="path of the field in the request, e.g. 'epoch.satellites[3].az_deg'")
    message: str = Field(description="what is wrong and what is valid")


class ErrorBody(BaseModel):
    """The body of every error response: an RFC 9457 problem details object (``application/problem+json``)."""

    type: str = Field(description="URI of the problem type: urn:shadowmatch:problem:<error>")
    title: str = Field(description="the HTTP status' reason phrase")
    status: int = Field(description="the HTTP status code")
    detail: str = Field(description="what was wrong and what is valid")
    instance: str | None = Field(None, description="the request path")
    error: str = Field(description="short code: validation_error, bad_request, not_found, …")
    message: str = Field(description="the same text as detail (kept for clients of the earlier error body)")
    errors: list[FieldProblem] | None = Field(None, description="one entry per invalid field (validation errors)")
    request_id: str | None = None


def _title(status: int) -> str:
    from http import HTTPStatus

    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "Error"


class ProblemResponse(JSONResponse):
    media_type = PROBLEM_JSON


def problem_body(status: int, code: str, message: str, detail: list[dict[str, str]] | None = None,
                 instance: str | None = None) -> dict[str, Any]:
    """The problem details object of an error (see the module)."""
    body: dict[str, Any] = {"type": PROBLEM_TYPE + code, "title": _title(status), "status": status,
                            "detail": message}
    if instance:
        body["instance"] = instance
    body["error"] = code
    body["message"] = message
    if detail is not None:
        body["errors"] = detail
    body["request_id"] = get_request_id()
    return body


def error_response(
    status: int, code: str, message: str, detail: list[dict[str, str]] | None = None,
    headers: dict[str, str] | None = None, instance: str | None = None,
) -> JSONResponse:
    """An ``application/problem+json`` answer (``detail``: the per-field errors, sent as ``errors``)."""
    return ProblemResponse(problem_body(status, code, message, detail, instance), status_code=status, headers=headers)


# --- pydantic errors → compact field messages --------------------------------------------------------


def _loc_to_field(loc: Sequence[Any]) -> str:
    parts = list(loc)
    prefix = ""
    if parts and parts[0] in ("body",):
        parts = parts[1:]
    elif parts and parts[0] in ("query", "path", "header", "cookie"):
        prefix = f"{parts[0]}."
        parts = parts[1:]
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        elif isinstance(p, str) and (p.startswith("function-") or p in ("json-or-python", "lax-or-strict")):
            continue  # pydantic union/validator branch tags, not field names
        else:
            out += ("." if out else "") + str(p)
    return prefix + (out or "body")


def _short(v: Any) -> str | None:
    if isinstance(v, bool) or v is None:
        return None
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        return repr(v)
    if isinstance(v, str) and len(v) <= 40:
        return repr(v)
    return None


def _message(err: dict[str, Any]) -> str:
    t = err.get("type", "")
    ctx = err.get("ctx") or {}
    msg: str
    if t == "less_than":
        msg = f"must be < {ctx.get('lt')}"
    elif t == "less_than_equal":
        msg = f"must be ≤ {ctx.get('le')}"
    elif t == "greater_than":
        msg = f"must be > {ctx.get('gt')}"
    elif t == "greater_than_equal":
        msg = f"must be ≥ {ctx.get('ge')}"
    elif t == "finite_number":
        msg = "must be a finite number"
    elif t == "missing":
        return "is required"
    elif t == "extra_forbidden":
        return "is not a known field"
    elif t == "too_long":
        msg = f"must have at most {ctx.get('max_length')} items or characters"
    elif t == "too_short":
        msg = f"must have at least {ctx.get('min_length')} items or characters"
    elif t in ("value_error", "assertion_error"):
        msg = str(err.get("msg", "")).removeprefix("Value error, ").removeprefix("Assertion failed, ")
    else:
        msg = str(err.get("msg", "is invalid"))
        msg = msg[:1].lower() + msg[1:] if msg.startswith("Input should") else msg
    got = _short(err.get("input"))
    if got is not None and t not in ("value_error",):
        msg += f", got {got}"
    return msg


def field_errors_from_pydantic(errors: Sequence[Any], prefix: Sequence[Any] = ()) -> list[dict[str, str]]:
    """pydantic / FastAPI error dicts → ``[{"field", "message"}]``."""
    out = []
    for e in errors:
        loc = (*prefix, *e.get("loc", ()))
        out.append({"field": _loc_to_field(loc), "message": _message(e)})
    return out


# --- handlers -------------------------------------------------------------------------------------


async def _on_validation(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, RequestValidationError | ValidationError)
    detail = field_errors_from_pydantic(exc.errors())
    fe = FieldError(detail)
    return error_response(422, "validation_error", str(fe), detail, instance=request.url.path)


async def _on_shadowmatch(request: Request, exc: Exception) -> JSONResponse:
    status, code = status_of(exc)
    headers: dict[str, str] = {}
    if isinstance(exc, RateLimitedError):
        headers[RETRY_AFTER_HEADER] = str(exc.retry_after_s)
    if isinstance(exc, AuthMissingError):
        headers["WWW-Authenticate"] = f'ApiKey header="{API_KEY_HEADER}"'
    if isinstance(exc, ArchiveSourceError | TileFormatError):
        pass  # not a bug here: the archive's bytes failed; its source's health log says so once, not per request
    elif status >= 500:
        log.error("request failed: %s", exc, exc_info=exc, extra={"request_id": get_request_id()})
    detail = exc.detail if isinstance(exc, FieldError) else None
    return error_response(status, code, str(exc), detail, headers or None, instance=request.url.path)


async def _on_http(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StarletteHTTPException)
    code = _HTTP_CODES.get(exc.status_code, "error")
    message = exc.detail if isinstance(exc.detail, str) else code
    if exc.status_code == 404 and message == "Not Found":
        message = f"no endpoint at {request.url.path}; see /docs for the API"
    if exc.status_code == 405:
        message = f"method {request.method} is not allowed on {request.url.path}"
    return error_response(exc.status_code, code, message, headers=dict(exc.headers or {}) or None,
                          instance=request.url.path)


LOGGED = "_shadowmatch_logged"
"""Attribute set on an exception once it has been logged, so that the request middleware (which sees it
again: Starlette re-raises after answering) does not log it a second time."""


async def _on_unexpected(request: Request, exc: Exception) -> JSONResponse:
    log.error("unhandled error: %r", exc, exc_info=exc, extra={"request_id": get_request_id()})
    with contextlib.suppress(AttributeError, TypeError):
        setattr(exc, LOGGED, True)
    return error_response(500, "internal_error", "internal server error", instance=request.url.path)


def install_exception_handlers(app: FastAPI) -> None:
    """Register the handlers that turn every error into :class:`ErrorBody` JSON."""
    app.add_exception_handler(RequestValidationError, _on_validation)
    app.add_exception_handler(ValidationError, _on_validation)
    app.add_exception_handler(ShadowMatchError, _on_shadowmatch)
    app.add_exception_handler(StarletteHTTPException, _on_http)
    app.add_exception_handler(Exception, _on_unexpected)


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorBody, "description": "bad request (message says what is valid)"},
    401: {"model": ErrorBody, "description": "API key missing"},
    403: {"model": ErrorBody, "description": "API key not valid"},
    404: {"model": ErrorBody, "description": "no such dataset or tile"},
    413: {"model": ErrorBody, "description": "request body too large"},
    422: {"model": ErrorBody, "description": "a field out of range (detail names each field)"},
    429: {"model": ErrorBody, "description": "rate limited; see Retry-After"},
}
