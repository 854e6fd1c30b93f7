"""The cache's SQLite index (``index.sqlite3``): every query the cache makes, in one place.

Tables: ``tiles`` (state ``present`` or ``absent``, ETag, size, when added, last access), ``datasets``
(each dataset's TileJSON) and ``regions`` (name, dataset, bbox). WAL mode, so several processes can share
one cache directory. Imported when a cache is opened (``sqlite3`` costs ~10 ms of import time).

The write-ahead log is kept small: every write of many rows (absent tiles, last-access times, evictions)
is one transaction (in autocommit each row was its own, ~12 KB of WAL a row: 532 absent marks wrote a
4 MB WAL); SQLite checkpoints after :data:`WAL_AUTOCHECKPOINT_PAGES` pages and truncates the log to
:data:`WAL_SIZE_LIMIT_BYTES`; :meth:`TileIndex.checkpoint` empties it (after a download, an eviction, on
close). :meth:`TileIndex.disk_bytes` is what the index takes on disk, WAL included (the budget counts it).
A stored tile stays one transaction of its own, so that the index never lags its file by more than one.
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import threading
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from shadowmatch.client.errors import CacheError
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["Entry", "TileIndex"]

Entry = tuple[str, str | None, int]
"""(state, etag, size) of an indexed tile: state ``"present"`` or ``"absent"``."""

_SCHEMA = """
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

_TILE_KEY = "dataset=? AND z=? AND x=? AND y=?"

WAL_AUTOCHECKPOINT_PAGES = 64
"""SQLite checkpoints the WAL into the database after this many pages (of 4 KiB): 256 KiB, not 4 MiB."""
WAL_SIZE_LIMIT_BYTES = 256 * 1024
"""After a checkpoint the WAL file is truncated to at most this size (``journal_size_limit``)."""


def _key(dataset: str, tile: TileId) -> tuple[str, int, int, int]:
    return dataset, int(tile[0]), int(tile[1]), int(tile[2])


class TileIndex:
    """The index at ``path`` (created if needed); thread-safe. Errors are :class:`CacheError`."""

    def __init__(self, path: Path, root: Path) -> None:
        self.path = path
        self._root = root
        try:
            self._db = sqlite3.connect(path, timeout=30.0, check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute(f"PRAGMA wal_autocheckpoint={WAL_AUTOCHECKPOINT_PAGES}")
            self._db.execute(f"PRAGMA journal_size_limit={WAL_SIZE_LIMIT_BYTES}")
            self._db.executescript(_SCHEMA)
        except sqlite3.Error as exc:
            raise CacheError(f"cannot open the tile cache at {root}: {exc}") from None
        self.lock = threading.RLock()

    def execute(self, sql: str, params: Sequence[Any] = ()) -> list[Any]:
        """Run one statement; its rows."""
        with self.lock:
            try:
                return self._db.execute(sql, params).fetchall()
            except sqlite3.Error as exc:
                raise CacheError(f"tile cache index {self.path}: {exc}") from None

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        """Run one statement for many rows, in one transaction (all or none)."""
        if not rows:
            return
        with self.lock:
            try:
                self._db.execute("BEGIN IMMEDIATE")
                try:
                    self._db.executemany(sql, rows)
                except BaseException:
                    self._db.execute("ROLLBACK")
                    raise
                self._db.execute("COMMIT")
            except sqlite3.Error as exc:
                raise CacheError(f"tile cache index {self.path}: {exc}") from None

    def checkpoint(self) -> None:
        """Move the WAL into the database and truncate it to 0 bytes (best effort: another process reading
        the cache may hold it; SQLite's own checkpoints still bound it)."""
        with self.lock, contextlib.suppress(sqlite3.Error):
            self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()

    def disk_bytes(self) -> int:
        """Bytes the index takes on disk: the database, its WAL and its shared-memory file."""
        total = 0
        for suffix in ("", "-wal", "-shm"):
            with contextlib.suppress(OSError):
                total += self.path.with_name(self.path.name + suffix).stat().st_size
        return total

    def close(self) -> None:
        self.checkpoint()
        with self.lock, contextlib.suppress(sqlite3.Error):
            self._db.close()

    # --- tiles ---------------------------------------------------------------------------------------
    def entry(self, dataset: str, tile: TileId) -> Entry | None:
        rows = self.execute(f"SELECT state, etag, size FROM tiles WHERE {_TILE_KEY}", _key(dataset, tile))
        return (rows[0][0], rows[0][1], int(rows[0][2])) if rows else None

    def entries(self, dataset: str) -> dict[TileId, Entry]:
        rows = self.execute("SELECT z, x, y, state, etag, size FROM tiles WHERE dataset=?", (dataset,))
        return {TileId(int(z), int(x), int(y)): (s, e, int(n)) for z, x, y, s, e, n in rows}

    def put_present(self, dataset: str, tile: TileId, etag: str, size: int, now: float) -> None:
        self.execute(
            "INSERT OR REPLACE INTO tiles (dataset, z, x, y, state, etag, size, added, last_access) "
            "VALUES (?, ?, ?, ?, 'present', ?, ?, ?, ?)",
            (*_key(dataset, tile), etag, size, now, now),
        )

    def put_absent(self, dataset: str, tiles: Iterable[TileId], now: float) -> None:
        self.executemany(
            "INSERT OR REPLACE INTO tiles (dataset, z, x, y, state, etag, size, added, last_access) "
            "VALUES (?, ?, ?, ?, 'absent', NULL, 0, ?, ?)",
            [(*_key(dataset, t), now, now) for t in tiles],
        )

    def delete_tile(self, dataset: str, tile: TileId) -> None:
        self.execute(f"DELETE FROM tiles WHERE {_TILE_KEY}", _key(dataset, tile))

    def delete_tiles(self, items: Iterable[tuple[str, TileId]]) -> None:
        """Forget many tiles in one transaction."""
        self.executemany(f"DELETE FROM tiles WHERE {_TILE_KEY}", [_key(d, t) for d, t in items])

    def touch(self, times: dict[tuple[str, int, int, int], float]) -> None:
        """Record last-access times in one transaction (best effort: a busy index keeps the old ones)."""
        with contextlib.suppress(CacheError):
            self.executemany(f"UPDATE tiles SET last_access=? WHERE {_TILE_KEY}", [(t, *k) for k, t in times.items()])

    def total_bytes(self, dataset: str | None = None) -> int:
        if dataset is None:
            rows = self.execute("SELECT COALESCE(SUM(size), 0) FROM tiles")
        else:
            rows = self.execute("SELECT COALESCE(SUM(size), 0) FROM tiles WHERE dataset=?", (dataset,))
        return int(rows[0][0])

    def present_by_last_access(self) -> list[tuple[str, TileId]]:
        """Every cached tile, least recently used first."""
        rows = self.execute("SELECT dataset, z, x, y FROM tiles WHERE state='present' ORDER BY last_access ASC")
        return [(d, TileId(z, x, y)) for d, z, x, y in rows]

    def used_before(self, cutoff: float) -> list[tuple[str, TileId]]:
        """Tiles (present or absent) last used before ``cutoff`` [Unix s]."""
        return [(d, TileId(z, x, y)) for d, z, x, y in
                self.execute("SELECT dataset, z, x, y FROM tiles WHERE last_access < ?", (cutoff,))]

    def datasets_with_tiles(self) -> set[str]:
        return {r[0] for r in self.execute("SELECT DISTINCT dataset FROM tiles")}

    # --- datasets ------------------------------------------------------------------------------------
    def set_dataset_info(self, dataset: str, info: dict[str, Any], now: float) -> None:
        self.execute("INSERT OR REPLACE INTO datasets (dataset, info, updated) VALUES (?, ?, ?)",
                     (dataset, json.dumps(info), now))

    def dataset_info(self, dataset: str) -> dict[str, Any] | None:
        rows = self.execute("SELECT info FROM datasets WHERE dataset=?", (dataset,))
        return json.loads(rows[0][0]) if rows else None

    def datasets(self) -> list[str]:
        return [r[0] for r in self.execute("SELECT dataset FROM datasets ORDER BY dataset")]

    def delete_dataset(self, dataset: str) -> None:
        """Forget a dataset and its regions (its tiles are deleted one by one by the caller)."""
        self.execute("DELETE FROM regions WHERE dataset=?", (dataset,))
        self.execute("DELETE FROM datasets WHERE dataset=?", (dataset,))

    # --- regions -------------------------------------------------------------------------------------
    def put_region(self, name: str, dataset: str, bbox: Sequence[float], now: float) -> None:
        """Record a region, or refresh its last sync (keeping when it was created)."""
        rows = self.execute("SELECT created FROM regions WHERE name=?", (name,))
        created = rows[0][0] if rows else now
        self.execute(
            "INSERT OR REPLACE INTO regions (name, dataset, min_lon, min_lat, max_lon, max_lat, created, last_sync) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (name, dataset, *bbox, created, now),
        )

    def region(self, name: str) -> tuple[str, tuple[float, float, float, float]] | None:
        """(dataset, bbox) of a region, or None."""
        rows = self.execute("SELECT dataset, min_lon, min_lat, max_lon, max_lat FROM regions WHERE name=?", (name,))
        return (rows[0][0], tuple(rows[0][1:])) if rows else None

    def region_bboxes(self, dataset: str, *, besides: str) -> list[tuple[float, float, float, float]]:
        """The bboxes of a dataset's regions other than ``besides``."""
        return [tuple(r) for r in self.execute(
            "SELECT min_lon, min_lat, max_lon, max_lat FROM regions WHERE dataset=? AND name<>?", (dataset, besides))]

    def regions(self) -> list[tuple[str, str, tuple[float, float, float, float], float, float]]:
        """(name, dataset, bbox, created, last_sync) of every region, by name."""
        return [(n, d, (a, b, c, e), created, last) for n, d, a, b, c, e, created, last in self.execute(
            "SELECT name, dataset, min_lon, min_lat, max_lon, max_lat, created, last_sync FROM regions ORDER BY name")]

    def delete_region(self, name: str) -> None:
        self.execute("DELETE FROM regions WHERE name=?", (name,))

