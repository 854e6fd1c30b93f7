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
- **Every read is verified**: the header and CRC32 of the payload (:func:`verify_tile`), that it is the
  tile asked for, and its strong ETag (:func:`etag_of`) against the one recorded when it was stored.
  A file that fails is deleted and reported as :class:`CorruptCacheError`; the client's tile source
  then fetches it again (or, offline, reports it missing).
- **Byte budget** (``max_bytes``): after a write that takes the cache over its budget, the least
  recently used tiles are evicted (tiles of the download in progress are protected).

Tiles known to be *absent* from a dataset (inside a downloaded region, but not in the archive, e.g. no
outdoor points) are recorded too, so that offline matching can tell "empty" from "not downloaded".

:class:`CachedTiles` (``cache.source(dataset)``) is a :class:`~shadowmatch.core.archive.TileSource`
for the shared core's matching.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import sqlite3
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from datetime import timedelta
from pathlib import Path
from types import TracebackType
from typing import Any

from shadowmatch.client.errors import CacheError, CorruptCacheError
from shadowmatch.core.archive import etag_of
from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tileformat import DecodedTile, decode_tile, verify_tile
from shadowmatch.core.tiles import TileId, TileScheme

__all__ = [
    "DEFAULT_MAX_BYTES",
    "CachedTiles",
    "Region",
    "TileCache",
    "default_cache_dir",
]

log = logging.getLogger("shadowmatch.client.cache")

DEFAULT_MAX_BYTES = 4 * 1024**3
"""Default byte budget of the cache: 4 GiB."""

_DATASET_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")
_TMP_MAX_AGE_S = 3600.0
_TOUCH_FLUSH = 256

BBox = tuple[float, float, float, float]


def default_cache_dir() -> Path:
    """``$SHADOWMATCH_CACHE_DIR`` if set, else the platform's user cache directory for shadowmatch."""
    env = os.environ.get("SHADOWMATCH_CACHE_DIR")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("shadowmatch", appauthor=False))


def check_dataset_id(dataset: str) -> str:
    """``dataset`` after checking it is a safe id (letters, digits, ``.``, ``_``, ``-``; ≤ 128)."""
    if not isinstance(dataset, str) or not _DATASET_RE.match(dataset) or ".." in dataset:
        raise CacheError(
            f"dataset id {dataset!r} is not valid: use 1-128 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    return dataset


@dataclass(frozen=True)
class Region:
    """A cached region: a dataset and a lon/lat box [deg], with how much of it is on disk.

    ``n_tiles`` tiles cover the box; ``n_cached`` are on disk (``n_absent`` more are known to be
    absent from the dataset); ``bytes`` the cached payloads' size; times are Unix seconds.
    """

    name: str
    dataset: str
    bbox: BBox
    n_tiles: int
    n_cached: int
    n_absent: int
    bytes: int
    created: float
    last_sync: float

    @property
    def complete(self) -> bool:
        """Every tile of the box is cached or known absent."""
        return self.n_cached + self.n_absent >= self.n_tiles


def region_name(dataset: str, bbox: Sequence[float]) -> str:
    """The default name of a region: ``dataset:min_lon,min_lat,max_lon,max_lat`` (6 decimals)."""
    return f"{dataset}:" + ",".join(f"{float(v):.6f}" for v in bbox)


@dataclass
class _Stats:
    hits: int = 0
    disk_reads: int = 0
    corrupt: int = 0
    writes: int = 0
    evicted: int = 0
    touched: dict[tuple[str, int, int, int], float] = field(default_factory=dict)


class TileCache:
    """The on-disk tile cache (thread-safe; several processes may share one directory).

    ``cache_dir`` defaults to :func:`default_cache_dir`; ``max_bytes`` is the byte budget (None: no
    limit); ``memory_tiles`` how many decoded tiles to keep in memory for matching.
    """

    def __init__(
        self,
        cache_dir: str | os.PathLike[str] | None = None,
        *,
        max_bytes: int | None = DEFAULT_MAX_BYTES,
        memory_tiles: int = 64,
    ) -> None:
        self.root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        self.max_bytes = max_bytes
        try:
            (self.root / "tmp").mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(self.root / "index.sqlite3", timeout=30.0, check_same_thread=False,
                                       isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.executescript(
                """
                CREATE TABLE IF NOT EXISTS tiles (
                    dataset TEXT NOT NULL, z INTEGER NOT NULL, x INTEGER NOT NULL, y INTEGER NOT NULL,
                    state TEXT NOT NULL, etag TEXT, size INTEGER NOT NULL DEFAULT 0,
                    added REAL NOT NULL, last_access REAL NOT NULL,
                    PRIMARY KEY (dataset, z, x, y));
                CREATE INDEX IF NOT EXISTS tiles_lru ON tiles (last_access);
                CREATE TABLE IF NOT EXISTS datasets (dataset TEXT PRIMARY KEY, info TEXT NOT NULL, updated REAL NOT NULL);
                CREATE TABLE IF NOT EXISTS regions (
                    name TEXT PRIMARY KEY, dataset TEXT NOT NULL,
                    min_lon REAL, min_lat REAL, max_lon REAL, max_lat REAL,
                    created REAL NOT NULL, last_sync REAL NOT NULL);
                """
            )
        except (OSError, sqlite3.Error) as exc:
            raise CacheError(f"cannot open the tile cache at {self.root}: {exc}") from None
        self._lock = threading.RLock()
        self._mem: OrderedDict[tuple[str, TileId], DecodedTile] = OrderedDict()
        self._mem_tiles = max(0, memory_tiles)
        self._schemes: dict[str, TileScheme] = {}
        self.stats = _Stats()
        self._sweep_tmp()

    # --- housekeeping ------------------------------------------------------------------------------
    def _sweep_tmp(self) -> None:
        now = time.time()
        for p in (self.root / "tmp").iterdir():
            with contextlib.suppress(OSError):
                if now - p.stat().st_mtime > _TMP_MAX_AGE_S:
                    p.unlink()

    def _exec(self, sql: str, params: Sequence[Any] = ()) -> list[Any]:
        with self._lock:
            try:
                return self._db.execute(sql, params).fetchall()
            except sqlite3.Error as exc:
                raise CacheError(f"tile cache index {self.root / 'index.sqlite3'}: {exc}") from None

    def flush(self) -> None:
        """Write pending last-access times to the index."""
        with self._lock:
            touched, self.stats.touched = self.stats.touched, {}
            if touched:
                with contextlib.suppress(sqlite3.Error):
                    self._db.executemany(
                        "UPDATE tiles SET last_access=? WHERE dataset=? AND z=? AND x=? AND y=?",
                        [(t, *k) for k, t in touched.items()],
                    )

    def close(self) -> None:
        """Flush and close the index (the cache object is unusable afterwards)."""
        with self._lock:
            self.flush()
            with contextlib.suppress(sqlite3.Error):
                self._db.close()
            self._mem.clear()

    def __enter__(self) -> TileCache:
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
        self._exec(
            "INSERT OR REPLACE INTO datasets (dataset, info, updated) VALUES (?, ?, ?)",
            (dataset, json.dumps(info), time.time()),
        )
        with self._lock:
            self._schemes.pop(dataset, None)

    def dataset_info(self, dataset: str) -> dict[str, Any] | None:
        """The stored metadata of a dataset, or None if it was never cached."""
        rows = self._exec("SELECT info FROM datasets WHERE dataset=?", (dataset,))
        return json.loads(rows[0][0]) if rows else None

    def datasets(self) -> list[str]:
        """Ids of the datasets this cache knows."""
        return [r[0] for r in self._exec("SELECT dataset FROM datasets ORDER BY dataset")]

    def scheme(self, dataset: str) -> TileScheme:
        """The tile scheme of a cached dataset; raises :class:`CacheError` if it is unknown."""
        with self._lock:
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
        with self._lock:
            self._schemes[dataset] = s
        return s

    # --- tiles -------------------------------------------------------------------------------------
    def path_for(self, dataset: str, tile: TileId) -> Path:
        """Where a tile's payload lives on disk."""
        check_dataset_id(dataset)
        z, x, y = (int(v) for v in tile)
        return self.root / dataset / str(z) / str(x) / f"{y}.smt"

    def entry(self, dataset: str, tile: TileId) -> tuple[str, str | None, int] | None:
        """(state, etag, size) from the index — state ``"present"`` or ``"absent"`` — or None."""
        z, x, y = (int(v) for v in tile)
        rows = self._exec("SELECT state, etag, size FROM tiles WHERE dataset=? AND z=? AND x=? AND y=?",
                          (dataset, z, x, y))
        return (rows[0][0], rows[0][1], int(rows[0][2])) if rows else None

    def entries(self, dataset: str) -> dict[TileId, tuple[str, str | None, int]]:
        """Every indexed tile of a dataset: {tile: (state, etag, size)}."""
        rows = self._exec("SELECT z, x, y, state, etag, size FROM tiles WHERE dataset=?", (dataset,))
        return {TileId(int(z), int(x), int(y)): (s, e, int(n)) for z, x, y, s, e, n in rows}

    def in_memory(self, dataset: str, tile: TileId) -> bool:
        """True if the tile is decoded in the in-memory LRU (it was verified when it was loaded)."""
        with self._lock:
            return (dataset, TileId(*(int(v) for v in tile))) in self._mem

    def file_ok(self, dataset: str, tile: TileId, size: int) -> bool:
        """True if the tile's file exists with ``size`` bytes (no read, no verification)."""
        try:
            return self.path_for(dataset, tile).stat().st_size == size
        except OSError:
            return False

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
        final = self.path_for(dataset, t)
        tmp = self.root / "tmp" / f"{dataset}-{t.z}-{t.x}-{t.y}.{os.getpid()}.{uuid.uuid4().hex[:8]}"
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                f.write(payload)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, final)
            _fsync_dir(final.parent)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise CacheError(f"cannot write tile {t} to {final}: {exc.strerror or exc}") from None
        now = time.time()
        self._exec(
            "INSERT OR REPLACE INTO tiles (dataset, z, x, y, state, etag, size, added, last_access) "
            "VALUES (?, ?, ?, ?, 'present', ?, ?, ?, ?)",
            (dataset, t.z, t.x, t.y, actual, len(payload), now, now),
        )
        with self._lock:
            self._mem.pop((dataset, t), None)
            self.stats.writes += 1

    def mark_absent(self, dataset: str, tiles: Iterable[TileId]) -> None:
        """Record tiles the dataset does not have (so they are not 'missing' when offline)."""
        now = time.time()
        rows = [(dataset, int(t[0]), int(t[1]), int(t[2]), now, now) for t in tiles]
        if not rows:
            return
        with self._lock:
            try:
                self._db.executemany(
                    "INSERT OR REPLACE INTO tiles (dataset, z, x, y, state, etag, size, added, last_access) "
                    "VALUES (?, ?, ?, ?, 'absent', NULL, 0, ?, ?)",
                    rows,
                )
            except sqlite3.Error as exc:
                raise CacheError(f"tile cache index: {exc}") from None
        for d, z, x, y, _, _ in rows:
            with contextlib.suppress(OSError):
                self.path_for(d, TileId(z, x, y)).unlink()

    def delete(self, dataset: str, tile: TileId) -> int:
        """Remove one tile (file first, then its index row); returns the bytes freed."""
        t = TileId(*(int(v) for v in tile))
        e = self.entry(dataset, t)
        with contextlib.suppress(FileNotFoundError):
            self.path_for(dataset, t).unlink()
        self._exec("DELETE FROM tiles WHERE dataset=? AND z=? AND x=? AND y=?", (dataset, t.z, t.x, t.y))
        with self._lock:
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
        p = self.path_for(dataset, t)
        try:
            payload = p.read_bytes()
        except FileNotFoundError:
            self.delete(dataset, t)  # the index outlived the file (e.g. killed mid-eviction)
            return None
        except OSError as exc:
            raise CacheError(f"cannot read cached tile {p}: {exc.strerror}") from None
        problem = None
        try:
            verify_tile(payload, expect=t)
        except TileFormatError as exc:
            problem = str(exc)
        if problem is None and e[1] is not None and etag_of(payload) != e[1]:
            problem = f"its ETag {etag_of(payload)} differs from the recorded {e[1]}"
        if problem is not None:
            self.delete(dataset, t)
            with self._lock:
                self.stats.corrupt += 1
            log.warning("cached tile %s/%s was corrupt and has been deleted: %s", dataset, t, problem)
            raise CorruptCacheError(f"cached tile {p} failed verification ({problem}); it has been deleted")
        self._touch(dataset, t)
        with self._lock:
            self.stats.disk_reads += 1
        return payload

    def _touch(self, dataset: str, t: TileId) -> None:
        with self._lock:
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
        with self._lock:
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
            with self._lock:
                self._mem[key] = decoded
                while len(self._mem) > self._mem_tiles:
                    self._mem.popitem(last=False)
        return decoded

    def source(self, dataset: str, *, fetch: Callable[[TileId], bytes | None] | None = None) -> CachedTiles:
        """A :class:`~shadowmatch.core.archive.TileSource` over one dataset's cached tiles."""
        return CachedTiles(self, dataset, fetch=fetch)

    # --- budget and eviction -----------------------------------------------------------------------
    def total_bytes(self, dataset: str | None = None) -> int:
        """Bytes of cached payloads (of one dataset, or all)."""
        if dataset is None:
            rows = self._exec("SELECT COALESCE(SUM(size), 0) FROM tiles")
        else:
            rows = self._exec("SELECT COALESCE(SUM(size), 0) FROM tiles WHERE dataset=?", (dataset,))
        return int(rows[0][0])

    def enforce_budget(self, *, protect: Iterable[tuple[str, TileId]] = ()) -> int:
        """Evict least-recently-used tiles until the cache fits ``max_bytes``; returns bytes freed.

        Tiles in ``protect`` (``(dataset, tile)`` pairs) are kept.
        """
        if self.max_bytes is None:
            return 0
        self.flush()
        total = self.total_bytes()
        if total <= self.max_bytes:
            return 0
        keep = {(d, int(t[0]), int(t[1]), int(t[2])) for d, t in protect}
        freed = 0
        rows = self._exec(
            "SELECT dataset, z, x, y, size FROM tiles WHERE state='present' ORDER BY last_access ASC"
        )
        for d, z, x, y, _size in rows:
            if total - freed <= self.max_bytes:
                break
            if (d, z, x, y) in keep:
                continue
            freed += self.delete(d, TileId(z, x, y))
            with self._lock:
                self.stats.evicted += 1
        if freed:
            log.info("cache over its budget of %d bytes: evicted %d bytes of least recently used tiles",
                     self.max_bytes, freed)
        return freed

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
        if region is None and dataset is None and older_than is None:
            raise CacheError("evict() needs a region, a dataset or older_than (clear() empties the cache)")
        self.flush()
        freed = 0
        if region is not None:
            name = region.name if isinstance(region, Region) else str(region)
            rows = self._exec("SELECT dataset, min_lon, min_lat, max_lon, max_lat FROM regions WHERE name=?", (name,))
            if not rows:
                known = ", ".join(r.name for r in self.regions()) or "none"
                raise CacheError(f"no cached region named {name!r} (cached regions: {known})")
            d = rows[0][0]
            scheme = self.scheme(d)
            mine = set(scheme.tiles_for_bbox(*rows[0][1:]))
            others: set[TileId] = set()
            for r in self._exec("SELECT min_lon, min_lat, max_lon, max_lat FROM regions WHERE dataset=? AND name<>?",
                                (d, name)):
                others.update(scheme.tiles_for_bbox(*r))
            for t in sorted(mine - others):
                freed += self.delete(d, t)
            self._exec("DELETE FROM regions WHERE name=?", (name,))
        if dataset is not None:
            for t in self.entries(dataset):
                freed += self.delete(dataset, t)
            self._exec("DELETE FROM regions WHERE dataset=?", (dataset,))
            self._exec("DELETE FROM datasets WHERE dataset=?", (dataset,))
        if older_than is not None:
            age_s = older_than.total_seconds() if isinstance(older_than, timedelta) else float(older_than)
            cutoff = time.time() - age_s
            for d, z, x, y in self._exec("SELECT dataset, z, x, y FROM tiles WHERE last_access < ?", (cutoff,)):
                freed += self.delete(d, TileId(z, x, y))
        return freed

    def clear(self) -> int:
        """Remove every tile, region and dataset; returns the bytes freed."""
        freed = 0
        for d in {r[0] for r in self._exec("SELECT DISTINCT dataset FROM tiles")} | set(self.datasets()):
            freed += self.evict(dataset=d)
        return freed

    # --- regions -----------------------------------------------------------------------------------
    def add_region(self, dataset: str, bbox: Sequence[float], *, name: str | None = None) -> str:
        """Record (or refresh) a region; returns its name."""
        b = tuple(float(v) for v in bbox)
        if len(b) != 4:
            raise CacheError(f"bbox must be (min_lon, min_lat, max_lon, max_lat), got {bbox!r}")
        name = name or region_name(dataset, b)
        now = time.time()
        rows = self._exec("SELECT created FROM regions WHERE name=?", (name,))
        created = rows[0][0] if rows else now
        self._exec(
            "INSERT OR REPLACE INTO regions (name, dataset, min_lon, min_lat, max_lon, max_lat, created, last_sync) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (name, dataset, *b, created, now),
        )
        return name

    def regions(self) -> list[Region]:
        """The cached regions, with how much of each is on disk."""
        out = []
        for name, d, a, b, c, e, created, last in self._exec(
            "SELECT name, dataset, min_lon, min_lat, max_lon, max_lat, created, last_sync FROM regions ORDER BY name"
        ):
            ents = self.entries(d)
            try:
                tiles = self.scheme(d).tiles_for_bbox(a, b, c, e)
            except CacheError:
                tiles = []
            got = [ents[t] for t in tiles if t in ents]
            out.append(Region(
                name=name, dataset=d, bbox=(a, b, c, e), n_tiles=len(tiles),
                n_cached=sum(1 for s in got if s[0] == "present"),
                n_absent=sum(1 for s in got if s[0] == "absent"),
                bytes=sum(s[2] for s in got), created=created, last_sync=last,
            ))
        return out


def _zoom_of(info: dict[str, Any]) -> int | None:
    """The archive's one zoom: ``zoom``, else TileJSON's ``minzoom`` when it equals ``maxzoom``."""
    if "zoom" in info:
        return int(info["zoom"])
    if "minzoom" in info and info.get("maxzoom", info["minzoom"]) == info["minzoom"]:
        return int(info["minzoom"])
    return None


def _fsync_dir(path: Path) -> None:
    """fsync a directory so a rename in it survives a power cut (a no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class CachedTiles:
    """One dataset's cached tiles as a :class:`~shadowmatch.core.archive.TileSource`.

    ``get_decoded`` returns the decoded tile; for a tile that is not cached (or was corrupt and has
    just been deleted) it calls ``fetch(tile)`` when given (online), stores the payload and returns it,
    and otherwise records the tile in :attr:`missing` and returns None. Tiles known to be absent from
    the dataset return None without counting as missing.
    """

    def __init__(self, cache: TileCache, dataset: str, *, fetch: Callable[[TileId], bytes | None] | None = None) -> None:
        self.cache = cache
        self.dataset = check_dataset_id(dataset)
        self._scheme = cache.scheme(dataset)
        self.fetch = fetch
        self.missing: set[TileId] = set()
        self.fetched: set[TileId] = set()

    @property
    def scheme(self) -> TileScheme:
        return self._scheme

    def get_decoded(self, tile: TileId) -> DecodedTile | None:
        t = TileId(*(int(v) for v in tile))
        try:
            d = self.cache.get_decoded(self.dataset, t)
        except CorruptCacheError:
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
