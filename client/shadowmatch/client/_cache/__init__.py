"""A verified on-disk cache of skymask tiles, with a byte budget and least-recently-used eviction.

Layout under ``cache_dir`` (default ``platformdirs.user_cache_dir("shadowmatch")``)::

    {cache_dir}/index.sqlite3                   one index: tiles (ETag, size, last access), datasets, regions
    {cache_dir}/{dataset}/{z}/{x}/{y}.smt       one tile payload, byte for byte as the server sent it
    {cache_dir}/tmp/                            temporary files of writes in progress

Guarantees:

- **No half-written file is ever visible.** A tile is written to ``tmp/``, flushed and fsynced, then
  renamed over its final name (an atomic rename on the same file system); only then does the index
  learn about it. A process killed at any moment leaves either the old state or the new one (plus,
  at worst, a stale temporary file that the next open sweeps away).
- **Every read is verified**: the header and CRC32 of the payload
  (:func:`~shadowmatch.core.tiles.tileformat.verify_tile`), that it is the tile asked for, and its strong ETag
  (:func:`~shadowmatch.core.tiles.archive.etag_of`) against the one recorded when it was stored. A file that
  fails is deleted and reported as :class:`~shadowmatch.client.CorruptCacheError`; the client's tile
  source then fetches it again (or, offline, reports it missing).
- **Byte budget** (``max_bytes``): after a write that takes the cache over its budget, the least
  recently used tiles are evicted (tiles of the download in progress are protected).

Tiles known to be *absent* from a dataset (inside a downloaded region, but not in the archive, e.g. no
outdoor points) are recorded too, so that offline matching can tell "empty" from "not downloaded".

The modules, by concept:

- ``_index``: the SQLite index, every query in one place (``sqlite3`` is imported when a cache opens);
- ``_files``: the payload files: paths, atomic writes, reads, the temporary folder;
- ``_store``: :class:`TileStore`, tiles and datasets over the two, verified, with a memory LRU;
- ``_regions``: :class:`Region`, recording and listing regions;
- ``_budget``: the byte budget and eviction;
- ``_source``: :class:`CachedTiles`, a :class:`~shadowmatch.core.tiles.archive.TileSource` for the core's matching;
- ``_tilecache``: :class:`TileCache`, the public face: the store plus regions, budget and the source.
"""

from __future__ import annotations

from shadowmatch.client._cache._files import check_dataset_id
from shadowmatch.client._cache._regions import BBox, Region
from shadowmatch.client._cache._source import CachedTiles
from shadowmatch.client._cache._store import DEFAULT_MAX_BYTES, TileStore, default_cache_dir
from shadowmatch.client._cache._tilecache import TileCache

__all__ = [
    "DEFAULT_MAX_BYTES",
    "BBox",
    "CachedTiles",
    "Region",
    "TileCache",
    "TileStore",
    "check_dataset_id",
    "default_cache_dir",
]
