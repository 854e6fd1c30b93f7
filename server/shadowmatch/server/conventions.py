"""HTTP conventions that every route shares, in two pure ASGI middlewares and one response helper.

- :class:`HttpConventions` (just inside the request context, so it wraps the tile fast path and the routes
  alike): ``HEAD`` wherever ``GET`` works (the request runs as a ``GET``, the body is dropped, the headers
  — ``Content-Length`` included — stay those of the ``GET``, RFC 9110 §9.3.2); the ``RateLimit-*``
  headers of the caller's quota (:class:`~shadowmatch.server.security.RateState`, left in the scope by the
  rate limit); ``Vary: X-API-Key`` on ``/v1`` answers when keys are configured, so that a shared cache (a
  CDN) keys what it keeps on the key and never hands one caller's answer to a request without one; and
  ``HEAD`` in the ``Allow`` header of a 405 wherever ``GET`` is listed; and ``414`` (JSON, connection closed)
  for a request line over :data:`MAX_REQUEST_LINE_BYTES`, before any path reads it.
- :class:`JsonGzip` (inside the fast path, so tile GETs never see it): gzip for JSON bodies of at least
  :data:`GZIP_MIN_BYTES` when the request accepts it, ``Vary: Accept-Encoding`` on every JSON answer.
  Nothing else is compressed: tile payloads are zstd inside and go out as stored.
- :func:`cached_json`: a JSON answer with a weak ``ETag`` (the body's hash; weak, because gzip may change
  the bytes on the wire), ``Cache-Control`` and ``Vary``, and a ``304`` when ``If-None-Match`` lists the ETag:
  TileJSON, manifests and the dataset list.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from collections.abc import Sequence
from typing import Any

from fastapi import Request, Response

from shadowmatch.core.wire import (
    API_KEY_HEADER,
    API_PREFIX,
    ETAG_HEADER,
    IF_NONE_MATCH_HEADER,
    WEAK_ETAG_PREFIX,
)
from shadowmatch.server.errors import FieldError, error_response
from shadowmatch.server.middleware import ASGIApp, Message, Receive, Scope, Send
from shadowmatch.server.state import RATE_STATE

__all__ = [
    "GZIP_MIN_BYTES",
    "MAX_IF_NONE_MATCH_CHARS",
    "MAX_REQUEST_LINE_BYTES",
    "HttpConventions",
    "JsonGzip",
    "accepts_gzip",
    "cached_json",
    "etag_matches",
    "if_none_match_of",
    "json_etag",
    "request_line_bytes",
]

GZIP_MIN_BYTES = 512
"""JSON bodies shorter than this go out uncompressed (gzip's header and the work cost more than they save)."""

MAX_REQUEST_LINE_BYTES = 8192
"""Longest request line answered [bytes] (nginx's default buffer for it is 8 KiB): a longer one is a ``414``.
(Lines far longer than that may be refused by the HTTP server itself before the app sees them: uvicorn's
httptools parser answers a bare ``400`` to a request that does not fit its buffers.)"""

_VARY = b"vary"
_API_KEY_NAME = API_KEY_HEADER.encode()
_V1 = API_PREFIX + "/"


def _add_vary(headers: list[tuple[bytes, bytes]], name: bytes) -> None:
    """Add ``name`` to the response's ``Vary`` (one header, comma-separated; no duplicates)."""
    for i, (k, v) in enumerate(headers):
        if k.lower() == _VARY:
            present = {p.strip().lower() for p in v.split(b",")}
            if name.lower() not in present and b"*" not in present:
                headers[i] = (k, v + b", " + name)
            return
    headers.append((_VARY, name))


class HttpConventions:
    """HEAD, ``RateLimit-*``, ``Vary: X-API-Key`` and ``Allow`` for every response (see the module)."""

    def __init__(self, app: ASGIApp, *, keys_enabled: bool, rate_limited: bool = True) -> None:
        self.app = app
        self.keys_enabled = keys_enabled
        self.rate_limited = rate_limited  # False: no RateLimit-* state can be left in the scope

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if request_line_bytes(scope) > MAX_REQUEST_LINE_BYTES:
            resp = error_response(414, "uri_too_long", f"the request line is longer than {MAX_REQUEST_LINE_BYTES} "
                                  "bytes: shorten the URL", headers={"Connection": "close"})
            await resp(scope, receive, send)
            return
        head = scope.get("method") == "HEAD"
        if scope.get("method") == "GET" and not (self.keys_enabled or self.rate_limited):
            # nothing to add to a GET without keys or quotas (a 405 to a GET cannot list GET in its Allow)
            await self.app(scope, receive, send)
            return
        # A HEAD runs as a GET on a copy of the scope: the server's own scope keeps saying HEAD (uvicorn and
        # h11 send no body for it), and what the app leaves in the scope is copied back for the access log.
        inner = dict(scope, method="GET") if head else scope
        vary_key = self.keys_enabled and str(scope.get("path", "")).startswith(_V1)

        async def send_wrapper(message: Message) -> None:
            if message["type"] == "http.response.start":
                state = inner.get(RATE_STATE)
                status = message["status"]
                if state is not None or vary_key or status == 405:
                    headers = list(message.get("headers", ()))
                    if state is not None:
                        headers += state.headers()
                    if vary_key:
                        _add_vary(headers, _API_KEY_NAME)
                    if status == 405:
                        _allow_head(headers)
                    message = {**message, "headers": headers}
            elif head and message["type"] == "http.response.body":
                if message.get("more_body", False):
                    return
                message = {"type": "http.response.body", "body": b"", "more_body": False}
            await send(message)

        try:
            await self.app(inner, receive, send_wrapper)
        finally:
            if head:
                for k, v in inner.items():
                    if k != "method":
                        scope[k] = v


def request_line_bytes(scope: Scope) -> int:
    """The length of the request line ``METHOD TARGET HTTP/x.y`` [bytes], as far as the scope tells it."""
    raw = scope.get("raw_path") or str(scope.get("path", "")).encode()
    qs = scope.get("query_string", b"")
    return len(scope.get("method", "")) + len(raw) + (len(qs) + 1 if qs else 0) + len(" ") * 2 + len("HTTP/1.1")


def _allow_head(headers: list[tuple[bytes, bytes]]) -> None:
    for i, (k, v) in enumerate(headers):
        if k.lower() == b"allow":
            methods = [m.strip() for m in v.split(b",")]
            if b"GET" in methods and b"HEAD" not in methods:
                headers[i] = (k, v + b", HEAD")
            return


def accepts_gzip(accept_encoding: str | None) -> bool:
    """Does an ``Accept-Encoding`` value accept gzip (``gzip`` or ``*`` with a q-value above 0)?"""
    if not accept_encoding:
        return False
    star: bool | None = None
    for part in accept_encoding.split(","):
        coding, _, params = part.strip().partition(";")
        coding = coding.strip().lower()
        q = 1.0
        for p in params.split(";"):
            name, _, value = p.strip().partition("=")
            if name.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
        if coding in ("gzip", "x-gzip"):
            return q > 0
        if coding == "*":
            star = q > 0
    return bool(star)


def _is_json(content_type: bytes) -> bool:
    ct = content_type.split(b";")[0].strip().lower()
    return ct == b"application/json" or (ct.startswith(b"application/") and ct.endswith(b"+json"))


class JsonGzip:
    """gzip for JSON answers (see the module); every other response passes through untouched."""

    def __init__(self, app: ASGIApp, *, min_bytes: int = GZIP_MIN_BYTES, level: int = 6) -> None:
        self.app = app
        self.min_bytes = min_bytes
        self.level = level

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        accept = None
        for k, v in scope.get("headers", ()):
            if k == b"accept-encoding":
                accept = v.decode("latin-1")
        wants = accepts_gzip(accept)
        start: Message | None = None
        chunks: list[bytes] = []
        buffering = False

        async def send_wrapper(message: Message) -> None:
            nonlocal start, buffering
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", ()))
                ctype = next((v for k, v in headers if k.lower() == b"content-type"), b"")
                encoded = any(k.lower() == b"content-encoding" for k, _ in headers)
                if not _is_json(ctype) or encoded:
                    await send(message)
                    return
                _add_vary(headers, b"Accept-Encoding")
                message = {**message, "headers": headers}
                if not wants or message["status"] in (204, 304):
                    await send(message)
                    return
                start, buffering = message, True
                return
            if message["type"] == "http.response.body" and buffering:
                chunks.append(message.get("body", b""))
                if message.get("more_body", False):
                    return
                buffering = False
                body = b"".join(chunks)
                assert start is not None
                headers = [(k, v) for k, v in start["headers"] if k.lower() != b"content-length"]
                if len(body) >= self.min_bytes:
                    body = gzip.compress(body, compresslevel=self.level, mtime=0)
                    headers.append((b"content-encoding", b"gzip"))
                headers.append((b"content-length", str(len(body)).encode()))
                await send({**start, "headers": headers})
                await send({"type": "http.response.body", "body": body, "more_body": False})
                return
            await send(message)

        await self.app(scope, receive, send_wrapper)


MAX_IF_NONE_MATCH_CHARS = 2048
"""Longest ``If-None-Match`` (all its field lines together) answered; longer is a 422."""


def if_none_match_of(values: Sequence[str]) -> str | None:
    """The request's ``If-None-Match``: its field lines combined into one list (RFC 9110 §5.3), None without
    one; :class:`FieldError` (422) beyond :data:`MAX_IF_NONE_MATCH_CHARS` characters."""
    if not values:
        return None
    value = ", ".join(values)
    if len(value) > MAX_IF_NONE_MATCH_CHARS:
        raise FieldError.one("header.if-none-match",
                             f"must have at most {MAX_IF_NONE_MATCH_CHARS} characters, got {len(value)}")
    return value


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """RFC 9110 §13.1.2: does ``If-None-Match`` list ``etag`` (weak comparison) or ``*``?"""
    if not if_none_match:
        return False
    want = etag.removeprefix(WEAK_ETAG_PREFIX)
    for part in if_none_match.split(","):
        p = part.strip()
        if p == "*" or p.removeprefix(WEAK_ETAG_PREFIX) == want:
            return True
    return False


def json_etag(body: bytes) -> str:
    """Weak ETag of a JSON body: ``W/"<32 hex>"`` (first 128 bits of its SHA-256)."""
    return f'{WEAK_ETAG_PREFIX}"{hashlib.sha256(body).hexdigest()[:32]}"'


def cached_json(request: Request, content: Any, *, max_age_s: int) -> Response:
    """``content`` as JSON with ``ETag``, ``Cache-Control: public, max-age=…`` and ``Vary: Accept-Encoding``;
    ``304`` (no body, the same headers) when the request's ``If-None-Match`` lists the ETag."""
    body = json.dumps(content, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode("utf-8")
    etag = json_etag(body)
    headers = {ETAG_HEADER: etag, "Cache-Control": f"public, max-age={max_age_s}", "Vary": "Accept-Encoding"}
    if etag_matches(if_none_match_of(request.headers.getlist(IF_NONE_MATCH_HEADER)), etag):
        return Response(status_code=304, headers=headers)
    return Response(content=body, media_type="application/json", headers=headers)
