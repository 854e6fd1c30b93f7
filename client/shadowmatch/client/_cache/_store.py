""":class:`TileStore`: the cache's tiles and datasets, verified, over the index, the files and a memory LRU."""

from __future__ import annotations

import contextlib
import logging
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self

from shadowmatch.client._cache._files import TileFiles, check_dataset_id
from shadowmatch.client.errors import CacheError, CorruptCacheError
from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles.archive import etag_of
from shadowmatch.core.tiles.tileformat import DecodedTile, decode_tile, verify_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

if TYPE_CHECKING:
    from shadowmatch.client._cache._index import Entry, TileIndex

__all__ = ["DEFAULT_MAX_BYTES", "TileStore", "default_cache_dir"]

log = logging.getLogger("shadowmatch.client.cache")

DEFAULT_MAX_BYTES = 4 * 1024**3
"""Default byte budget of the cache: 4 GiB."""

_TOUCH_FLUSH = 256


def default_cache_dir() -> Path:
    """``$SHADOWMATCH_CACHE_DIR`` if set, else the platform's user cache directory for shadowmatch."""
    env = os.environ.get("SHADOWMATCH_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("shadowmatch", appauthor=False))


@dataclass
class _Stats:
    hits: int = 0
    disk_reads: int = 0
    corrupt: int = 0
    writes: int = 0
    evicted: int = 0
    touched: dict[tuple[str, int, int, int], float] = field(default_factory=dict)


class TileStore:
    """The tiles and datasets of a cache directory: every write verified and atomic, every read verified,
    decoded tiles kept in a memory LRU. :class:`~shadowmatch.client.TileCache` adds regions, the byte
    budget and eviction; see it for the arguments."""

    def __init__(
        self,
        cache_dir: str | os.PathLike[str] | None = None,
        *,
        max_bytes: int | None = DEFAULT_MAX_BYTES,
        memory_tiles: int = 64,
    ) -> None:
        from shadowmatch.client._cache._index import TileIndex  # sqlite3: only once a cache is opened

        self.root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.max_bytes = max_bytes
        self.files = TileFiles(self.root)
        try:
            self.files.tmp.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CacheError(f"cannot open the tile cache at {self.root}: {exc}") from None
        self.index: TileIndex = TileIndex(self.root / "index.sqlite3", self.root)
        self.lock = threading.RLock()
        """Guards the memory LRU, the schemes and :attr:`stats`."""
        self._mem: OrderedDict[tuple[str, TileId], DecodedTile] = OrderedDict()
        self._mem_tiles = max(0, memory_tiles)
        self._schemes: dict[str, TileScheme] = {}
        self.stats = _Stats()
        self.files.sweep_tmp()

    # --- housekeeping ------------------------------------------------------------------------------
    def _exec(self, sql: str, params: Sequence[Any] = ()) -> list[Any]:
        """Raw SQL on the index (for maintenance and tests)."""
        return self.index.execute(sql, params)

    def flush(self) -> None:
        """Write pending last-access times to the index."""
        with self.lock:
            touched, self.stats.touched = self.stats.touched, {}
            if touched:
                self.index.touch(touched)

    def close(self) -> None:
        """Flush and close the index (the cache object is unusable afterwards)."""
        with self.lock:
            self.flush()
            self.index.close()
            self._mem.clear()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # --- datasets ----------------------------------------------------------------------------------
    def set_dataset_info(self, dataset: str, info: dict[str, Any]) -> None:
        """Remember a dataset's metadata (its TileJSON), so that offline matching knows its grid."""
        check_dataset_id(dataset)
        if _zoom_of(info) is None or "points_per_side" not in info:
            raise CacheError(
                f"dataset {dataset!r} metadata lacks 'zoom' (or TileJSON 'minzoom' = 'maxzoom') or "
                "'points_per_side'; cannot cache its tiles"
            )
        old = self.dataset_info(dataset)
        if old is not None and (_zoom_of(old), old.get("points_per_side")) != (_zoom_of(info), info["points_per_side"]):
            # the dataset was rebuilt on another grid: its cached tiles belong to the old one
            log.warning("dataset %r changed its grid; dropping its cached tiles", dataset)
            for t in self.entries(dataset):
                self.delete(dataset, t)
        self.index.set_dataset_info(dataset, info, time.time())
        with self.lock:
            self._schemes.pop(dataset, None)

    def dataset_info(self, dataset: str) -> dict[str, Any] | None:
        """The stored metadata of a dataset, or None if it was never cached."""
        return self.index.dataset_info(dataset)

    def datasets(self) -> list[str]:
        """Ids of the datasets this cache knows."""
        return self.index.datasets()

    def scheme(self, dataset: str) -> TileScheme:
        """The tile scheme of a cached dataset; raises :class:`CacheError` if it is unknown."""
        with self.lock:
            s = self._schemes.get(dataset)
        if s is not None:
            return s
        info = self.dataset_info(dataset)
        if info is None:
            raise CacheError(
                f"dataset {dataset!r} is not in the cache at {self.root} (cached: "
                f"{', '.join(self.datasets()) or 'none'}); download a region of it first"
            )
        s = TileScheme(int(_zoom_of(info) or 0), int(info["points_per_side"]))
        with self.lock:
            self._schemes[dataset] = s
        return s

    # --- tiles -------------------------------------------------------------------------------------
    def path_for(self, dataset: str, tile: TileId) -> Path:
        """Where a tile's payload lives on disk."""
        return self.files.path_for(dataset, tile)

    def entry(self, dataset: str, tile: TileId) -> Entry | None:
        """(state, etag, size) from the index — state ``"present"`` or ``"absent"`` — or None."""
        return self.index.entry(dataset, tile)

    def entries(self, dataset: str) -> dict[TileId, Entry]:
        """Every indexed tile of a dataset: {tile: (state, etag, size)}."""
        return self.index.entries(dataset)

    def in_memory(self, dataset: str, tile: TileId) -> bool:
        """True if the tile is decoded in the in-memory LRU (it was verified when it was loaded)."""
        with self.lock:
            return (dataset, TileId(*(int(v) for v in tile))) in self._mem

    def file_ok(self, dataset: str, tile: TileId, size: int) -> bool:
        """True if the tile's file exists with ``size`` bytes (no read, no verification)."""
        return self.files.size_ok(dataset, tile, size)

    def is_current(self, dataset: str, tile: TileId, etag: str | None, *, verify: bool = False) -> bool:
        """True if the cache holds ``tile`` with ``etag`` (any ETag if None) and its file is there
        with the recorded size; ``verify=True`` also reads and checks the file (deleting it if bad)."""
        e = self.entry(dataset, tile)
        if e is None or e[0] != "present" or (etag is not None and e[1] != etag):
            return False
        if not self.file_ok(dataset, tile, e[2]):
            return False
        if verify:
            try:
                self.get_payload(dataset, tile)
            except CorruptCacheError:
                return False
        return True

    def put(self, dataset: str, tile: TileId, payload: bytes, etag: str | None = None) -> None:
        """Store a tile after verifying it (header, checksum, tile id and, if given, the ETag).

        Raises :class:`~shadowmatch.core.errors.TileFormatError` for a bad payload and
        :class:`CacheError` for an ETag mismatch or a write failure; nothing is stored then.
        """
        t = TileId(*(int(v) for v in tile))
        verify_tile(payload, expect=t)
        actual = etag_of(payload)
        if etag is not None and etag != actual:
            raise CacheError(f"tile {t}: payload ETag {actual} does not match the expected {etag}")
        self.files.write(dataset, t, payload)  # the file first: the index never names a half-written one
        self.index.put_present(dataset, t, actual, len(payload), time.time())
        with self.lock:
            self._mem.pop((dataset, t), None)
            self.stats.writes += 1

    def mark_absent(self, dataset: str, tiles: Iterable[TileId]) -> None:
        """Record tiles the dataset does not have (so they are not 'missing' when offline)."""
        ts = [TileId(*(int(v) for v in t)) for t in tiles]
        self.index.put_absent(dataset, ts, time.time())
        for t in ts:
            with contextlib.suppress(OSError):
                self.files.remove(dataset, t)

    def delete_many(self, items: Iterable[tuple[str, TileId]]) -> int:
        """Remove many tiles: their files, then their index rows in one transaction; returns the bytes freed."""
        todo = [(d, TileId(*(int(v) for v in t))) for d, t in items]
        if not todo:
            return 0
        freed = 0
        by_dataset: dict[str, dict[TileId, Entry]] = {}
        for d, t in todo:
            e = (by_dataset[d] if d in by_dataset else by_dataset.setdefault(d, self.entries(d))).get(t)
            freed += e[2] if e else 0
            self.files.remove(d, t)
            with self.lock:
                self._mem.pop((d, t), None)
                self.stats.touched.pop((d, t.z, t.x, t.y), None)
        self.index.delete_tiles(todo)
        return freed

    def checkpoint(self) -> None:
        """Empty the index's write-ahead log into the database (after a download or an eviction)."""
        self.flush()
        self.index.checkpoint()

    def index_bytes(self) -> int:
        """Bytes the index takes on disk (with its WAL): part of the byte budget."""
        return self.index.disk_bytes()

    def disk_bytes(self) -> int:
        """Bytes the cache takes on disk as its budget counts them: the payloads and the index."""
        return self.total_bytes() + self.index_bytes()

    def payload_budget(self) -> int | None:
        """Bytes left for tile payloads under ``max_bytes`` once the index is counted (None: no limit)."""
        return None if self.max_bytes is None else max(0, self.max_bytes - self.index_bytes())

    def delete(self, dataset: str, tile: TileId) -> int:
        """Remove one tile (file first, then its index row); returns the bytes freed."""
        t = TileId(*(int(v) for v in tile))
        e = self.entry(dataset, t)
        self.files.remove(dataset, t)
        self.index.delete_tile(dataset, t)
        with self.lock:
            self._mem.pop((dataset, t), None)
            self.stats.touched.pop((dataset, t.z, t.x, t.y), None)
        return e[2] if e else 0

    def get_payload(self, dataset: str, tile: TileId) -> bytes | None:
        """The verified payload of a cached tile, or None if it is not cached (or known absent).

        Raises :class:`CorruptCacheError` (after deleting the file) if it fails verification.
        """
        t = TileId(*(int(v) for v in tile))
        e = self.entry(dataset, t)
        if e is None or e[0] != "present":
            return None
        payload = self.files.read(dataset, t)
        if payload is None:
            self.delete(dataset, t)  # the index outlived the file (e.g. killed mid-eviction)
            return None
        problem = None
        try:
            verify_tile(payload, expect=t)
        except TileFormatError as exc:
            problem = str(exc)
        if problem is None and e[1] is not None and etag_of(payload) != e[1]:
            problem = f"its ETag {etag_of(payload)} differs from the recorded {e[1]}"
        if problem is not None:
            self.delete(dataset, t)
            with self.lock:
                self.stats.corrupt += 1
            log.warning("cached tile %s/%s was corrupt and has been deleted: %s", dataset, t, problem)
            raise CorruptCacheError(
                f"cached tile {self.path_for(dataset, t)} failed verification ({problem}); it has been deleted"
            )
        self._touch(dataset, t)
        with self.lock:
            self.stats.disk_reads += 1
        return payload

    def _touch(self, dataset: str, t: TileId) -> None:
        with self.lock:
            self.stats.touched[(dataset, t.z, t.x, t.y)] = time.time()
            flush = len(self.stats.touched) >= _TOUCH_FLUSH
        if flush:
            self.flush()

    def get_decoded(self, dataset: str, tile: TileId) -> DecodedTile | None:
        """The decoded tile (kept in a small in-memory LRU), or None if it is not cached.

        Raises :class:`CorruptCacheError` like :meth:`get_payload`.
        """
        t = TileId(*(int(v) for v in tile))
        key = (dataset, t)
        with self.lock:
            hit = self._mem.get(key)
            if hit is not None:
                self._mem.move_to_end(key)
                self.stats.hits += 1
                self.stats.touched[(dataset, t.z, t.x, t.y)] = time.time()
                return hit
        payload = self.get_payload(dataset, t)
        if payload is None:
            return None
        try:
            decoded = decode_tile(payload, scheme=self.scheme(dataset))
        except TileFormatError as exc:  # passed the checksum yet does not decode: treat as corrupt
            self.delete(dataset, t)
            raise CorruptCacheError(f"cached tile {dataset}/{t} does not decode ({exc}); it has been deleted") from None
        if self._mem_tiles:
            with self.lock:
                self._mem[key] = decoded
                while len(self._mem) > self._mem_tiles:
                    self._mem.popitem(last=False)
        return decoded

    def total_bytes(self, dataset: str | None = None) -> int:
        """Bytes of cached payloads (of one dataset, or all)."""
        return self.index.total_bytes(dataset)


def _zoom_of(info: dict[str, Any]) -> int | None:
    """The archive's one zoom: ``zoom``, else TileJSON's ``minzoom`` when it equals ``maxzoom``."""
    if "zoom" in info:
        return int(info["zoom"])
    if "minzoom" in info and info.get("maxzoom", info["minzoom"]) == info["minzoom"]:
        return int(info["minzoom"])
    return None
