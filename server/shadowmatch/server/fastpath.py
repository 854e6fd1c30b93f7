"""A fast path for the hottest request, a tile GET that succeeds (200 or 304).

FastAPI's routing and dependency solving cost ~0.3 ms a request, several times the work of serving a
tile from the memory map. This pure ASGI middleware answers ``GET /v1/datasets/{id}/tiles/{z}/{x}/{y}``
itself when the dataset and tile exist and the key (if keys are configured) is valid, with the same
answer as the FastAPI route (``routes_datasets.get_tile``, which stays the documented route and the
fallback): both send what :class:`shadowmatch.server.tileanswer.TileAnswers` builds, with the same metrics
and rate limit. Everything else — other routes, a missing tile, a bad key,
bad coordinates — goes on to the app, so error handling stays in one place. A test checks that both
paths give identical responses. ``SHADOWMATCH_TILE_FAST_PATH=false`` turns it off. ``HEAD``, ``Vary`` and
the ``RateLimit-*`` headers are added around it, for both paths alike (:mod:`shadowmatch.server.conventions`).

:meth:`TileFastPath.quick` answers the plainest case before any middleware runs: a ``GET`` with no keys and no
rate limit configured, no ``Origin`` header, a request line within the limit and the payload in memory. The
request context (:class:`~shadowmatch.server.middleware.RequestContextMiddleware`) asks it first and, when it
answers, sends it with the request id, the metrics and the access-log line, skipping the layers that would add
nothing to it (``HttpConventions``, CORS). Anything else takes the whole stack.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from types import SimpleNamespace

from shadowmatch.core.errors import ShadowMatchError
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import (
    API_KEY_HEADER,
    IF_NONE_MATCH_HEADER,
    REQUEST_ID_HEADER,
    RETRY_AFTER_HEADER,
    TILE_PATH,
)
from shadowmatch.server.conventions import MAX_REQUEST_LINE_BYTES, if_none_match_of, request_line_bytes
from shadowmatch.server.datasets import Dataset
from shadowmatch.server.errors import (
    AuthInvalidError,
    AuthMissingError,
    FieldError,
    RateLimitedError,
    error_response,
)
from shadowmatch.server.middleware import ASGIApp, Receive, Scope, Send
from shadowmatch.server.state import RATE_CHECKED, RATE_STATE, ServerState
from shadowmatch.server.tileanswer import COORD_PATTERN, MAX_ZOOM, TileAnswer, TileAnswers

__all__ = ["TileFastPath"]

_TILE_RE = re.compile("^" + TILE_PATH.format(dataset=r"([^/]{1,64})", z=f"({COORD_PATTERN})", x=f"({COORD_PATTERN})",
                                              y=f"({COORD_PATTERN})") + "$")
_ROUTE = SimpleNamespace(path_format=TILE_PATH)
_MAX_MEMO = 1 << 16
"""Tile paths remembered (the memo is emptied when it reaches this size)."""
_API_KEY = API_KEY_HEADER.lower().encode()
_IF_NONE_MATCH = IF_NONE_MATCH_HEADER.lower().encode()
_ORIGIN = b"origin"
_REQUEST_ID = REQUEST_ID_HEADER.lower().encode()


class TileFastPath:
    def __init__(self, app: ASGIApp, *, state: ServerState, tiles: TileAnswers) -> None:
        self.app = app
        self.st = state
        self.tiles = tiles
        self._targets: dict[str, tuple[Dataset, TileId] | None] = {}
        self._generation = 0  # the datasets' generation the memo belongs to

    def _target(self, path: str) -> tuple[Dataset, TileId] | None:
        """The dataset and tile a tile path names, if it is one the fast path may answer (memoised)."""
        if self._generation != self.st.datasets.generation:  # archives reloaded: every memo may be stale
            self._targets.clear()
            self._generation = self.st.datasets.generation
        try:
            return self._targets[path]
        except KeyError:
            pass
        m = _TILE_RE.match(path)
        out: tuple[Dataset, TileId] | None = None
        if m is not None:
            ds = self.st.datasets.find(m.group(1))
            z, x, y = int(m.group(2)), int(m.group(3)), int(m.group(4))
            if ds is not None and z <= MAX_ZOOM and x < (1 << z) and y < (1 << z):
                out = (ds, TileId(z, x, y))
        if len(self._targets) >= _MAX_MEMO:
            self._targets.clear()
        self._targets[path] = out
        return out

    def plan(self, path: str, headers: Iterable[tuple[bytes, bytes]]) -> tuple[Dataset, TileId, str | None, str | None] | None:
        """(dataset, tile, If-None-Match, key label) when this is a tile GET the fast path may answer, else
        None (the route answers: other paths, unknown datasets, coordinates out of range, bad keys, a bad
        If-None-Match)."""
        target = self._target(path)
        if target is None:
            return None
        st = self.st
        ds, tile = target
        api_keys: list[str] = []
        inms: list[str] = []
        for k, v in headers:
            if k == _API_KEY:
                api_keys.append(v.decode("latin-1"))
            elif k == _IF_NONE_MATCH:
                inms.append(v.decode("latin-1"))
        # the route's own rules (one definition, routes_datasets / security): what they refuse, the route answers
        try:
            label = st.keys.check_all(api_keys)
            inm = if_none_match_of(inms)
        except (AuthMissingError, AuthInvalidError, FieldError):
            return None
        return ds, tile, inm, label

    def quick(self, scope: Scope) -> tuple[TileAnswer, bytes | None] | None:
        """The answer to a tile GET that no middleware would add to (see the module), with the request's
        ``X-Request-ID`` header (its first, None without), or None: then the request takes the whole stack.
        Synchronous, without side effects unless it answers (then it counts the tile)."""
        st = self.st
        if scope.get("method") != "GET" or st.keys.enabled or st.limiter.enabled:
            return None
        if request_line_bytes(scope) > MAX_REQUEST_LINE_BYTES:
            return None  # HttpConventions answers 414
        inms: list[str] = []
        rid: bytes | None = None
        for k, v in scope.get("headers", ()):
            if k == _ORIGIN:
                return None  # CORS adds its headers
            if k == _IF_NONE_MATCH:
                inms.append(v.decode("latin-1"))
            elif k == _REQUEST_ID and rid is None:
                rid = bytes(v)
        target = self._target(scope.get("path", ""))
        if target is None:
            return None
        ds, tile = target
        try:
            inm = if_none_match_of(inms)  # without keys, an X-API-Key header changes nothing (as in plan)
        except FieldError:
            return None
        payload = self.tiles.payload_nowait(ds, tile)
        if not isinstance(payload, bytes):  # not in memory (a remote block to fetch), or no such tile
            return None
        return self.tiles.answer(ds, tile, payload, inm), rid

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") != "GET":
            await self.app(scope, receive, send)
            return
        plan = self.plan(scope.get("path", ""), scope.get("headers", ()))
        if plan is None:
            await self.app(scope, receive, send)  # the route answers 401/403/404/422 in the usual shape
            return
        ds, tile, inm, label = plan
        st = self.st
        if st.limiter.enabled:
            client = scope.get("client")
            caller = label or (client[0] if client else "unknown")
            try:
                scope[RATE_STATE] = st.limiter.take(caller)  # RateLimit-* headers: HttpConventions
            except RateLimitedError as exc:
                scope[RATE_STATE] = exc.state
                st.metrics.rate_limited.inc()
                scope["route"] = _ROUTE
                resp = error_response(429, "rate_limited", str(exc), headers={RETRY_AFTER_HEADER: str(exc.retry_after_s)})
                await resp(scope, receive, send)
                return
            scope[RATE_CHECKED] = True  # a fallback to the route must not spend a second token
        payload = self.tiles.payload_nowait(ds, tile)
        if payload is False:  # a remote archive's bytes not in its block cache: fetch them off the event loop
            try:
                payload = await ds.payload_async(tile)
            except ShadowMatchError:
                await self.app(scope, receive, send)  # the route fails the same way, in the usual shape
                return
        if not isinstance(payload, bytes):
            await self.app(scope, receive, send)  # 404 from the route
            return
        status, headers, body = self.tiles.answer(ds, tile, payload, inm)  # what the route sends
        scope["route"] = _ROUTE
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})
