"""Pure ASGI middleware (no BaseHTTPMiddleware: it buffers responses and costs throughput).

- :class:`RequestContextMiddleware`: the request id (``X-Request-ID`` in and out), one access-log line
  per request, request count and latency metrics by route template, and a JSON 500 for anything that
  escapes the app. Given a ``quick`` answer (the tile fast path's :meth:`~shadowmatch.server.fastpath.TileFastPath.quick`),
  it asks it first and sends what it answers with the same request id, metrics and log line, without the
  layers inside.
- :class:`BodyLimitMiddleware`: refuses request bodies over a byte limit with 413, counting the bytes
  actually received (a missing or lying ``Content-Length`` does not get around it).
- :class:`PublicReadCors`: the default CORS when no origins are configured: GET and HEAD (tiles, TileJSON,
  manifests, the dataset list) readable from any origin, as martin and tileserver-gl do; other methods get
  no CORS headers (``SHADOWMATCH_CORS_ORIGINS`` configures Starlette's CORSMiddleware for them instead).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any, Protocol

import anyio

from shadowmatch.core.wire import REQUEST_ID_HEADER
from shadowmatch.server.context import REQUEST_ID_RE, new_request_id, request_id_var
from shadowmatch.server.errors import LOGGED, error_response
from shadowmatch.server.metrics import Metrics

__all__ = ["BodyLimitMiddleware", "PublicReadCors", "RequestContextMiddleware"]

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

_REQUEST_ID = REQUEST_ID_HEADER.lower().encode()

access_log = logging.getLogger("shadowmatch.server.access")
log = logging.getLogger("shadowmatch.server")


def _header(scope: Scope, name: bytes) -> bytes | None:
    return _header_in(scope.get("headers", ()), name)


class QuickAnswer(Protocol):
    """What a quick answer holds (:class:`~shadowmatch.server.tileanswer.TileAnswer` is one)."""

    @property
    def status(self) -> int: ...
    @property
    def headers(self) -> list[tuple[bytes, bytes]]: ...
    @property
    def body(self) -> bytes: ...


class RequestContextMiddleware:
    def __init__(self, app: ASGIApp, *, metrics: Metrics, access_log_enabled: bool = True,
                 quick: Callable[[Scope], tuple[QuickAnswer, bytes | None] | None] | None = None,
                 quick_route: str = "") -> None:
        self.app = app
        self.metrics = metrics
        self.access_log_enabled = access_log_enabled
        self.quick = quick
        self.quick_route = quick_route  # the route template of what ``quick`` answers, for metrics and the log

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if self.quick is not None:
            t0 = time.perf_counter()
            try:
                got = self.quick(scope)
            except Exception:  # the whole stack then answers it, with its error handling
                got = None
            if got is not None:
                answer, rid_raw = got  # the quick answer read the request's X-Request-ID with the other headers
                rid = _request_id(rid_raw)
                try:
                    await send({"type": "http.response.start", "status": answer.status,
                                "headers": [*answer.headers, (_REQUEST_ID, rid.encode("ascii"))]})
                    await send({"type": "http.response.body", "body": answer.body})
                finally:
                    self._done("GET", scope.get("path", ""), self.quick_route, answer.status,
                               time.perf_counter() - t0, rid)
                return
        rid = _request_id(_header(scope, _REQUEST_ID))
        rid_b = rid.encode("ascii")
        token = request_id_var.set(rid)
        scope.setdefault("state", {})["request_id"] = rid
        t0 = time.perf_counter()
        status = 0

        async def send_wrapper(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                headers = list(message.get("headers", ()))
                headers.append((_REQUEST_ID, rid_b))
                message["headers"] = headers
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        except Exception as exc:  # the app's handlers turn errors into JSON; this is the last resort
            if not getattr(exc, LOGGED, False):  # Starlette re-raises what its handler already logged
                log.error("unhandled error: %r", exc, exc_info=exc, extra={"request_id": rid})
            if status == 0:
                resp = error_response(500, "internal_error", "internal server error")
                await resp(scope, receive, send_wrapper)
            status = status or 500
        finally:
            route = scope.get("route")
            template = getattr(route, "path_format", None) or getattr(route, "path", None) or "unmatched"
            self._done(scope.get("method", ""), scope.get("path", ""), template, status, time.perf_counter() - t0, rid)
            request_id_var.reset(token)

    def _done(self, method: str, path: str, template: str, status: int, dt_s: float, rid: str) -> None:
        """The request's metrics and access-log line."""
        self.metrics.request_done(method, template, status, dt_s)
        if self.access_log_enabled:
            access_log.info(
                "%s %s %d %.1f ms", method, path, status, dt_s * 1e3,
                extra={"request_id": rid, "method": method, "path": path, "route": template,
                       "status": status, "duration_ms": round(dt_s * 1e3, 3)},
            )


def _request_id(raw: bytes | None) -> str:
    """The client's X-Request-ID when it is a valid one, else a new id."""
    if raw is not None:
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            return new_request_id()
        if REQUEST_ID_RE.match(text):
            return text
    return new_request_id()


def _header_in(headers: list[tuple[bytes, bytes]], name: bytes) -> bytes | None:
    for k, v in headers:
        if k == name:
            return bytes(v)
    return None


class BodyLimitMiddleware:
    """413 for request bodies over ``max_body_bytes`` (checked against Content-Length and counted); 408
    (and the connection closed) when a part of the body does not arrive within ``read_timeout_s`` of the
    last (a half-sent body no longer holds a connection open for as long as its sender likes)."""

    def __init__(self, app: ASGIApp, *, max_body_bytes: int, read_timeout_s: float = 10.0) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.read_timeout_s = read_timeout_s

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, size: str) -> None:
        resp = error_response(
            413, "payload_too_large",
            f"request body of {size} bytes is over the limit of {self.max_body_bytes} bytes",
        )
        await resp(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") in ("GET", "HEAD", "OPTIONS", "DELETE"):
            await self.app(scope, receive, send)
            return
        cl = _header(scope, b"content-length")
        if cl is not None:
            try:
                declared = int(cl)
            except ValueError:
                declared = -1
            if declared > self.max_body_bytes:
                await self._refuse(scope, receive, send, str(declared))
                return
        # Read the whole body (it is at most max_body_bytes), then replay it to the app.
        chunks: list[bytes] = []
        total = 0
        while True:
            try:
                with anyio.fail_after(self.read_timeout_s):
                    message = await receive()
            except TimeoutError:
                resp = error_response(
                    408, "request_timeout",
                    f"the request body stalled: no data for {self.read_timeout_s:g} s after {total} bytes",
                    headers={"Connection": "close"},
                )
                await resp(scope, receive, send)
                return
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            total += len(body)
            if total > self.max_body_bytes:
                await self._refuse(scope, receive, send, f"more than {self.max_body_bytes}")
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class PublicReadCors:
    """``Access-Control-Allow-Origin: *`` on GET and HEAD answers to a request with an ``Origin``, and the
    preflight of such reads (``OPTIONS`` with ``Access-Control-Request-Method: GET`` or ``HEAD``) answered 204.
    No credentials (``*`` forbids them); an API key travels as a header, which the preflight allows."""

    READ_METHODS = ("GET", "HEAD")

    def __init__(self, app: ASGIApp, *, allow_headers: list[str], expose_headers: list[str], max_age_s: int = 600) -> None:
        self.app = app
        self._allow_headers = ", ".join(allow_headers).encode()
        self._expose = ", ".join(expose_headers).encode()
        self._max_age = str(max_age_s).encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or _header(scope, b"origin") is None:
            await self.app(scope, receive, send)
            return
        method = scope["method"]
        if method == "OPTIONS":
            wanted = (_header(scope, b"access-control-request-method") or b"").decode("latin-1").upper()
            if wanted in self.READ_METHODS:
                await send({"type": "http.response.start", "status": 204, "headers": [
                    (b"access-control-allow-origin", b"*"), (b"access-control-allow-methods", b"GET, HEAD"),
                    (b"access-control-allow-headers", self._allow_headers), (b"access-control-max-age", self._max_age),
                    (b"content-length", b"0")]})
                await send({"type": "http.response.body", "body": b""})
                return
        if method not in self.READ_METHODS:
            await self.app(scope, receive, send)
            return

        async def send_cors(message: Message) -> None:
            if message["type"] == "http.response.start":
                message = dict(message)
                message["headers"] = [*message.get("headers", []), (b"access-control-allow-origin", b"*"),
                                      (b"access-control-expose-headers", self._expose)]
            await send(message)

        await self.app(scope, receive, send_cors)
