"""The one tile answer: what a tile GET gets back (status, headers, body), for the route and the fast path alike.

:class:`TileAnswers` builds it from a tile's payload and the request's ``If-None-Match``: ``200`` with the
payload as stored, or ``304`` with no body when ``If-None-Match`` lists the tile's ETag; both with the
``ETag`` and ``Cache-Control: public, max-age=…, immutable`` (:func:`tile_cache_control`), the ``200`` also
with ``Content-Type`` and ``Content-Length``. :meth:`TileAnswers.not_found` is the ``404``'s error. The FastAPI
route (:func:`shadowmatch.server.routes_datasets.get_tile`) and the ASGI fast path
(:class:`shadowmatch.server.fastpath.TileFastPath`) both send exactly this; what every answer gets on top
(``Vary: X-API-Key`` with keys, ``RateLimit-*``, ``HEAD``, CORS, the request id) is added around both by the
middleware (:mod:`shadowmatch.server.conventions`, :mod:`shadowmatch.server.middleware`).

Also here, as the one definition that the route and the fast path share: what a valid tile request is
(:data:`MAX_ZOOM`, :data:`COORD_PATTERN`).
"""

from __future__ import annotations

from typing import NamedTuple

from shadowmatch.core.errors import TileNotFoundError
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import TILE_MEDIA_TYPE
from shadowmatch.server.conventions import etag_matches
from shadowmatch.server.datasets import Dataset, DatasetRegistry
from shadowmatch.server.metrics import Metrics

__all__ = ["COORD_PATTERN", "MAX_ZOOM", "TileAnswer", "TileAnswers", "tile_cache_control"]

MAX_ZOOM = 30
"""Largest zoom of a tile request (``z > 30`` is a 422)."""
COORD_PATTERN = "[0-9]{1,10}"
"""A z, x or y the fast path reads itself: ASCII digits only (``\\d`` would take Arabic-Indic and other
digits, which the route refuses with 422). Anything else is left to the route."""

_MAX_MEMO = 1 << 16
"""Tiles whose header blocks are remembered (the memo is emptied when it reaches this size)."""
_MAX_PAYLOAD_MEMO_BYTES = 8 << 20
"""Payloads kept as bytes objects, so that a hot tile is not copied out of the archive on every GET [bytes]
(the memo is emptied when full; archives are immutable, and a reload empties it too)."""
_CT = TILE_MEDIA_TYPE.encode()

Headers = list[tuple[bytes, bytes]]


class TileAnswer(NamedTuple):
    """A tile GET's answer: ``status`` (200 or 304), ``headers`` (lower-case names, as ASGI sends them), ``body``."""

    status: int
    headers: Headers
    body: bytes


def tile_cache_control(max_age_s: int) -> str:
    """A tile's ``Cache-Control``: tiles are immutable under their URL (the archive's build id is in it)."""
    return f"public, max-age={max_age_s}, immutable"


class TileAnswers:
    """Builds :class:`TileAnswer` for the tiles of ``datasets`` and counts each in ``metrics``; the header blocks
    of recently answered tiles are remembered (forgotten when the archives are reloaded)."""

    def __init__(self, datasets: DatasetRegistry, metrics: Metrics, *, max_age_s: int) -> None:
        self.datasets = datasets
        self.metrics = metrics
        self.cache_control = tile_cache_control(max_age_s)
        self._cache_control = self.cache_control.encode()
        self._memo: dict[tuple[str, TileId], tuple[str, Headers, Headers]] = {}
        self._payloads: dict[tuple[str, TileId], bytes] = {}
        self._payload_bytes = 0
        self._generation = datasets.generation

    def _check_generation(self) -> None:
        if self._generation != self.datasets.generation:  # archives reloaded: the memos may be stale
            self._memo.clear()
            self._payloads.clear()
            self._payload_bytes = 0
            self._generation = self.datasets.generation

    def payload_nowait(self, ds: Dataset, tile: TileId) -> bytes | bool | None:
        """:meth:`Dataset.payload_nowait <shadowmatch.server.datasets.Dataset.payload_nowait>` (the bytes, None
        for no such tile, False when a remote archive must fetch them), recent payloads from memory."""
        self._check_generation()
        key = (ds.id, tile)
        hit = self._payloads.get(key)
        if hit is not None:
            return hit
        got = ds.payload_nowait(tile)
        if isinstance(got, bytes):
            if self._payload_bytes + len(got) > _MAX_PAYLOAD_MEMO_BYTES:
                self._payloads.clear()
                self._payload_bytes = 0
            self._payloads[key] = got
            self._payload_bytes += len(got)
        return got

    def answer(self, ds: Dataset, tile: TileId, payload: bytes, if_none_match: str | None) -> TileAnswer:
        """The answer for a tile the archive holds, ``payload`` its bytes: 200, or 304 when ``if_none_match``
        (the request's combined ``If-None-Match``, :func:`~shadowmatch.server.conventions.if_none_match_of`)
        lists its ETag."""
        self._check_generation()
        key = (ds.id, tile)
        hit = self._memo.get(key)
        if hit is None:
            info = ds.info(tile, payload)
            if info is None:  # pragma: no cover - a payload the archive holds always has an ETag
                raise TileNotFoundError(f"dataset {ds.id!r} has no tile {tile}")
            h304 = [(b"etag", info[1].encode()), (b"cache-control", self._cache_control)]
            h200 = [*h304, (b"content-length", str(len(payload)).encode()), (b"content-type", _CT)]
            hit = (info[1], h200, h304)
            if len(self._memo) >= _MAX_MEMO:
                self._memo.clear()
            self._memo[key] = hit
        etag, h200, h304 = hit
        if if_none_match is not None and etag_matches(if_none_match, etag):
            self.metrics.tile_served(ds.id, "304")
            return TileAnswer(304, list(h304), b"")
        self.metrics.tile_served(ds.id, "200", len(payload))
        return TileAnswer(200, list(h200), payload)

    def not_found(self, ds: Dataset, tile: TileId) -> TileNotFoundError:
        """The 404 of a tile the dataset does not hold (counted), saying why when the zoom is not the dataset's."""
        self.metrics.tile_served(ds.id, "404")
        zoom = ds.reader.scheme.zoom
        hint = f" (this dataset's tiles are at zoom {zoom})" if tile.z != zoom else " (outside the dataset's coverage)"
        return TileNotFoundError(f"dataset {ds.id!r} has no tile {tile}{hint}")
