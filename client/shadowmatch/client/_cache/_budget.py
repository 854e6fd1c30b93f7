"""The cache's byte budget and eviction: least recently used first, by region, dataset or age."""

from __future__ import annotations

import logging
import time
from collections.abc import Iterable
from datetime import timedelta

from shadowmatch.client._cache._regions import Region, tiles_only_in
from shadowmatch.client._cache._store import TileStore
from shadowmatch.client.errors import CacheError
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["clear", "enforce_budget", "evict"]

log = logging.getLogger("shadowmatch.client.cache")


def enforce_budget(cache: TileStore, protect: Iterable[tuple[str, TileId]]) -> int:
    """Evict least-recently-used tiles until the cache — payloads and index (:meth:`TileStore.disk_bytes`)
    — fits its ``max_bytes``, keeping the ``(dataset, tile)`` pairs in ``protect``; returns the bytes freed."""
    if cache.max_bytes is None:
        return 0
    cache.checkpoint()  # the index counts as it will stay: its WAL emptied
    budget = cache.payload_budget()
    assert budget is not None
    total = cache.total_bytes()
    if total <= budget:
        return 0
    keep = {(d, int(t[0]), int(t[1]), int(t[2])) for d, t in protect}
    sizes = {}
    victims: list[tuple[str, TileId]] = []
    over = total - budget
    for d, t in cache.index.present_by_last_access():
        if over <= 0:
            break
        if (d, *t) in keep:
            continue
        if d not in sizes:
            sizes[d] = cache.entries(d)
        e = sizes[d].get(t)
        over -= e[2] if e else 0
        victims.append((d, t))
    freed = cache.delete_many(victims)
    cache.checkpoint()
    with cache.lock:
        cache.stats.evicted += len(victims)
    if freed:
        log.info("cache over its budget of %d bytes: evicted %d bytes of least recently used tiles",
                 cache.max_bytes, freed)
    return freed


def evict(cache: TileStore, region: Region | str | None, dataset: str | None,
          older_than: timedelta | float | None) -> int:
    """Remove the tiles of a region (those no other region covers), of a dataset, or not used for
    ``older_than``; returns the bytes freed (see :meth:`TileCache.evict <shadowmatch.client.TileCache.evict>`)."""
    if region is None and dataset is None and older_than is None:
        raise CacheError("evict() needs a region, a dataset or older_than (clear() empties the cache)")
    cache.flush()
    freed = 0
    if region is not None:
        name = region.name if isinstance(region, Region) else str(region)
        d, tiles = tiles_only_in(cache, name)
        freed += cache.delete_many((d, t) for t in tiles)
        cache.index.delete_region(name)
    if dataset is not None:
        freed += cache.delete_many((dataset, t) for t in cache.entries(dataset))
        cache.index.delete_dataset(dataset)
    if older_than is not None:
        age_s = older_than.total_seconds() if isinstance(older_than, timedelta) else float(older_than)
        freed += cache.delete_many(cache.index.used_before(time.time() - age_s))
    cache.checkpoint()
    return freed


def clear(cache: TileStore) -> int:
    """Remove every tile, region and dataset; returns the bytes freed."""
    freed = 0
    for d in cache.index.datasets_with_tiles() | set(cache.datasets()):
        freed += evict(cache, None, d, None)
    return freed
