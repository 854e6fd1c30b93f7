"""A hostile tile server for the client SDK's drills (tests/client/test_hostile_server.py): the real server app
behind a pure ASGI wrapper that misbehaves on the routes the client downloads from, by ``mode``:

- ``"good"``: the app as it is;
- ``"huge_tile"``: every tile answered 200 with ``Content-Length: 10000000000``, then zeros;
- ``"endless_tile"``: every tile answered 200, chunked, never ending (no length declared);
- ``"endless_manifest"``: the tile manifest chunked, never ending (``{"tiles": [`` and entries for ever);
- ``"missing"``: every tile the manifest lists answered 404;
- ``"redirect"``: every ``/v1`` request answered 302 to itself;
- ``"deep"``: the manifest is ``[`` nested 200,000 deep;
- ``"overflow"``: the manifest lists its tiles with ``size_bytes: 1e400``;
- ``"bomb"``: every tile answered with a decompression bomb made from it (its zstd frame inflates to 2 GiB),
  its ETag and length the bomb's, the manifest unchanged.
"""

from __future__ import annotations

import json
import re
from typing import Any

__all__ = ["MODES", "HostileTiles"]

MODES = ("good", "huge_tile", "endless_tile", "endless_manifest", "missing", "redirect", "deep", "overflow", "bomb")
_TILE = re.compile(r"^/v1/datasets/[^/]+/tiles/\d+/\d+/\d+$")
_MANIFEST = re.compile(r"^/v1/datasets/[^/]+/tiles$")
_CHUNK = bytes(1 << 16)


class HostileTiles:
    """``HostileTiles(app)``: an ASGI app; set :attr:`mode` (one of :data:`MODES`) at any time."""

    def __init__(self, app: Any) -> None:
        self.app = app
        self.mode = "good"
        self.bytes_sent = 0
        self._bombs: dict[str, bytes] = {}

    async def _start(self, send: Any, status: int, headers: list[tuple[bytes, bytes]]) -> None:
        await send({"type": "http.response.start", "status": status, "headers": headers})

    async def _body(self, send: Any, data: bytes, more: bool) -> None:
        self.bytes_sent += len(data)
        await send({"type": "http.response.body", "body": data, "more_body": more})

    async def _stream_for_ever(self, send: Any, chunk: bytes, limit: int = 10_000_000_000) -> None:
        sent = 0
        try:
            while sent < limit:
                await self._body(send, chunk, True)
                sent += len(chunk)
        except Exception:  # the client went away
            return

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        mode = self.mode
        path = scope.get("path", "") if scope["type"] == "http" else ""
        if mode == "good" or not path.startswith("/v1"):
            await self.app(scope, receive, send)
            return
        if mode == "redirect":
            await self._start(send, 302, [(b"location", path.encode()), (b"content-length", b"0")])
            await self._body(send, b"", False)
            return
        if _TILE.match(path):
            if mode == "huge_tile":
                await self._start(send, 200, [(b"content-type", b"application/vnd.shadowmatch.skymask"),
                                              (b"content-length", b"10000000000")])
                await self._stream_for_ever(send, _CHUNK)
                return
            if mode == "endless_tile":
                await self._start(send, 200, [(b"content-type", b"application/vnd.shadowmatch.skymask")])
                await self._stream_for_ever(send, _CHUNK)
                return
            if mode == "bomb":
                await self._bomb(scope, receive, send, path)
                return
            if mode == "missing":
                body = json.dumps({"error": "not_found", "message": "no such tile"}).encode()
                await self._start(send, 404, [(b"content-type", b"application/json"),
                                              (b"content-length", str(len(body)).encode())])
                await self._body(send, body, False)
                return
        if _MANIFEST.match(path):
            if mode == "endless_manifest":
                await self._start(send, 200, [(b"content-type", b"application/json")])
                await self._body(send, b'{"dataset": "toy", "tiles": [', True)
                entry = b'{"z": 19, "x": 1, "y": 1, "size_bytes": 1, "etag": "\\"x\\"", "url": "u"},' * 512
                await self._stream_for_ever(send, entry)
                return
            if mode == "deep":
                body = b"[" * 200_000 + b"]" * 200_000
                await self._start(send, 200, [(b"content-type", b"application/json"),
                                              (b"content-length", str(len(body)).encode())])
                await self._body(send, body, False)
                return
            if mode == "overflow":
                await self._overflowing_manifest(scope, receive, send)
                return
        await self.app(scope, receive, send)

    async def _bomb(self, scope: dict[str, Any], receive: Any, send: Any, path: str) -> None:
        from shadowmatch.core.tiles.archive import etag_of
        from tests.support.bombs import make_bomb

        if path not in self._bombs:
            parts: list[bytes] = []

            async def keep(message: dict[str, Any]) -> None:
                if message["type"] == "http.response.body":
                    parts.append(message.get("body", b""))

            await self.app(scope, receive, keep)
            self._bombs[path] = make_bomb(b"".join(parts), 2 << 30, "declared")
        bomb = self._bombs[path]
        await self._start(send, 200, [(b"content-type", b"application/vnd.shadowmatch.skymask"),
                                      (b"etag", etag_of(bomb).encode()), (b"content-length", str(len(bomb)).encode())])
        await self._body(send, bomb, False)

    async def _overflowing_manifest(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        """The app's manifest with every ``size_bytes`` replaced by ``1e400`` (JSON allows the literal)."""
        parts: list[bytes] = []
        start: dict[str, Any] = {}

        async def keep(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                start.update(message)
            else:
                parts.append(message.get("body", b""))

        await self.app({**scope, "headers": [h for h in scope["headers"] if h[0] != b"accept-encoding"]}, receive, keep)
        body = re.sub(rb'"size_bytes":\s*\d+', b'"size_bytes": 1e400', b"".join(parts))
        headers = [(k, v) for k, v in start.get("headers", []) if k not in (b"content-length", b"etag")]
        await self._start(send, int(start.get("status", 500)), [*headers, (b"content-length", str(len(body)).encode())])
        await self._body(send, body, False)
