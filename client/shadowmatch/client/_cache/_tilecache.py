""":class:`TileCache`: the tile store with regions, a byte budget and eviction, and the core's tile source."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from datetime import timedelta

from shadowmatch.client._cache import _budget, _regions
from shadowmatch.client._cache._regions import Region
from shadowmatch.client._cache._source import CachedTiles
from shadowmatch.client._cache._store import TileStore
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["TileCache"]


class TileCache(TileStore):
    """The on-disk tile cache (thread-safe; several processes may share one directory).

    ``cache_dir`` defaults to :func:`default_cache_dir`; ``max_bytes`` is the byte budget (None: no
    limit); ``memory_tiles`` how many decoded tiles to keep in memory for matching.
    """

    def source(self, dataset: str, *, fetch: Callable[[TileId], bytes | None] | None = None) -> CachedTiles:
        """A :class:`~shadowmatch.core.tiles.archive.TileSource` over one dataset's cached tiles."""
        return CachedTiles(self, dataset, fetch=fetch)

    def enforce_budget(self, *, protect: Iterable[tuple[str, TileId]] = ()) -> int:
        """Evict least-recently-used tiles until the cache fits ``max_bytes``; returns bytes freed.

        Tiles in ``protect`` (``(dataset, tile)`` pairs) are kept.
        """
        return _budget.enforce_budget(self, protect)

    def evict(
        self,
        region: Region | str | None = None,
        *,
        dataset: str | None = None,
        older_than: timedelta | float | None = None,
    ) -> int:
        """Remove tiles; returns the bytes freed.

        - ``region`` (a :class:`Region` or its name): its tiles that no other region covers, and the
          region itself;
        - ``dataset``: every tile and region of that dataset;
        - ``older_than`` (a timedelta or seconds): tiles not used for that long (regions stay listed,
          as incomplete).

        At least one must be given; use :meth:`clear` to empty the cache.
        """
        return _budget.evict(self, region, dataset, older_than)

    def clear(self) -> int:
        """Remove every tile, region and dataset; returns the bytes freed."""
        return _budget.clear(self)

    def add_region(self, dataset: str, bbox: Sequence[float], *, name: str | None = None) -> str:
        """Record (or refresh) a region; returns its name."""
        return _regions.add_region(self, dataset, bbox, name)

    def regions(self) -> list[Region]:
        """The cached regions, with how much of each is on disk."""
        return _regions.list_regions(self)
