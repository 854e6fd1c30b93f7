"""One dataset's cached tiles as the core's :class:`~shadowmatch.core.tiles.archive.TileSource`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from shadowmatch.client._cache._files import check_dataset_id
from shadowmatch.client._cache._store import TileStore
from shadowmatch.client.errors import CorruptCacheError
from shadowmatch.core.tiles.tileformat import DecodedTile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = ["CachedTiles"]


class CachedTiles:
    """One dataset's cached tiles as a :class:`~shadowmatch.core.tiles.archive.TileSource`.

    ``get_decoded`` returns the decoded tile; for a tile that is not cached (or was corrupt and has
    just been deleted) it calls ``fetch(tile)`` when given (online), stores the payload and returns it,
    and otherwise records the tile in :attr:`missing` and returns None. Tiles known to be absent from
    the dataset return None without counting as missing; cached tiles that fail verification are deleted,
    recorded in :attr:`corrupt` and treated as not cached.
    """

    def __init__(self, cache: TileStore, dataset: str, *, fetch: Callable[[TileId], bytes | None] | None = None) -> None:
        self.cache = cache
        self.dataset = check_dataset_id(dataset)
        self._scheme = cache.scheme(dataset)
        self.fetch = fetch
        self.missing: set[TileId] = set()
        self.fetched: set[TileId] = set()
        self.corrupt: dict[TileId, str] = {}  # cached tiles that failed verification (deleted): what was wrong

    @property
    def scheme(self) -> TileScheme:
        return self._scheme

    @property
    def metadata(self) -> dict[str, Any]:
        """The dataset's stored metadata (its TileJSON: ``height_datum``, ``bounds``, …), so that matching on the
        device resolves the height datum as the server does."""
        return dict(self.cache.dataset_info(self.dataset) or {})

    def get_decoded(self, tile: TileId) -> DecodedTile | None:
        t = TileId(*(int(v) for v in tile))
        try:
            d = self.cache.get_decoded(self.dataset, t)
        except CorruptCacheError as exc:
            self.corrupt[t] = str(exc)
            d = None
        if d is not None:
            return d
        e = self.cache.entry(self.dataset, t)
        if e is not None and e[0] == "absent":
            return None
        if self.fetch is None:
            self.missing.add(t)
            return None
        payload = self.fetch(t)
        self.fetched.add(t)
        if payload is None:
            self.cache.mark_absent(self.dataset, [t])
            return None
        self.cache.put(self.dataset, t, payload)
        return self.cache.get_decoded(self.dataset, t)
