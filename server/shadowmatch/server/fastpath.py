"""A fast path for the hottest request, a tile GET that succeeds (200 or 304).

FastAPI's routing and dependency solving cost ~0.3 ms a request, several times the work of serving a
tile from the memory map. This pure ASGI middleware answers ``GET /v1/datasets/{id}/tiles/{z}/{x}/{y}``
itself when the dataset and tile exist and the key (if keys are configured) is valid, with the same
headers, body, metrics and rate limit as the FastAPI route (``routes_datasets.get_tile``, which stays
the documented route and the fallback). Everything else — other routes, a missing tile, a bad key,
bad coordinates — goes on to the app, so error handling stays in one place. A test checks that both
paths give identical responses. ``SHADOWMATCH_TILE_FAST_PATH=false`` turns it off. ``HEAD``, ``Vary`` and
the ``RateLimit-*`` headers are added around it, for both paths alike (:mod:`shadowmatch.server.conventions`).
"""

from __future__ import annotations

import re
from types import SimpleNamespace

from shadowmatch.core.tiles import TileId
from shadowmatch.core.wire import (
    API_KEY_HEADER,
    IF_NONE_MATCH_HEADER,
    RETRY_AFTER_HEADER,
    TILE_MEDIA_TYPE,
    TILE_PATH,
)
from shadowmatch.server.conventions import etag_matches, if_none_match_of
from shadowmatch.server.errors import (
    AuthInvalidError,
    AuthMissingError,
    FieldError,
    RateLimitedError,
    error_response,
)
from shadowmatch.server.middleware import ASGIApp, Receive, Scope, Send
from shadowmatch.server.routes_datasets import COORD_PATTERN, MAX_ZOOM
from shadowmatch.server.state import RATE_CHECKED, RATE_STATE, ServerState

__all__ = ["TileFastPath"]

_TILE_RE = re.compile("^" + TILE_PATH.format(dataset=r"([^/]{1,64})", z=f"({COORD_PATTERN})", x=f"({COORD_PATTERN})",
                                              y=f"({COORD_PATTERN})") + "$")
_ROUTE = SimpleNamespace(path_format=TILE_PATH)
_CT = TILE_MEDIA_TYPE.encode()
_API_KEY = API_KEY_HEADER.lower().encode()
_IF_NONE_MATCH = IF_NONE_MATCH_HEADER.lower().encode()


class TileFastPath:
    def __init__(self, app: ASGIApp, *, state: ServerState) -> None:
        self.app = app
        self.st = state
        self._cache_control = f"public, max-age={state.settings.tile_max_age_s}, immutable".encode()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("method") != "GET":
            await self.app(scope, receive, send)
            return
        m = _TILE_RE.match(scope.get("path", ""))
        if m is None:
            await self.app(scope, receive, send)
            return
        st = self.st
        ds = st.datasets.find(m.group(1))
        z, x, y = int(m.group(2)), int(m.group(3)), int(m.group(4))
        if ds is None or z > MAX_ZOOM or x >= (1 << z) or y >= (1 << z):
            await self.app(scope, receive, send)
            return
        api_keys: list[str] = []
        inms: list[str] = []
        for k, v in scope.get("headers", ()):
            if k == _API_KEY:
                api_keys.append(v.decode("latin-1"))
            elif k == _IF_NONE_MATCH:
                inms.append(v.decode("latin-1"))
        # the route's own rules (one definition, routes_datasets / security): what they refuse, the route answers
        try:
            label = st.keys.check_all(api_keys)
            inm = if_none_match_of(inms)
        except (AuthMissingError, AuthInvalidError, FieldError):
            await self.app(scope, receive, send)  # the route answers 401/403/422 in the usual shape
            return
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
        tile = TileId(z, x, y)
        payload = ds.payload(tile)
        if payload is None:
            await self.app(scope, receive, send)  # 404 from the route
            return
        info = ds.info(tile, payload)
        assert info is not None
        etag = info[1]
        scope["route"] = _ROUTE
        headers: list[tuple[bytes, bytes]] = [(b"etag", etag.encode()), (b"cache-control", self._cache_control)]
        if etag_matches(inm, etag):
            st.metrics.tile_served(ds.id, "304")
            await send({"type": "http.response.start", "status": 304, "headers": headers})
            await send({"type": "http.response.body", "body": b""})
            return
        st.metrics.tile_served(ds.id, "200", len(payload))
        headers += [(b"content-length", str(len(payload)).encode()), (b"content-type", _CT)]
        await send({"type": "http.response.start", "status": 200, "headers": headers})
        await send({"type": "http.response.body", "body": payload})

