"""Archives of skymask tiles: PMTiles v3 files (one file, HTTP range reads, CDN friendly).

Tile type "unknown" (our own payload, :mod:`shadowmatch.core.tileformat`), tile compression "none"
(the payload compresses itself), and JSON metadata (:data:`REQUIRED_METADATA`). Written with the
``pmtiles`` package's directory code; read through a memory map with the whole directory parsed once.

Writes are atomic: tiles are spooled to a temporary file next to the target, the archive is written
to ``NAME.tmp-PID`` and renamed over the target only after an fsync, so an interrupted write never
leaves a file that looks valid.
"""

from __future__ import annotations

import contextlib
import functools
import gzip
import hashlib
import json
import mmap
import os
import tempfile
import threading
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol

from pmtiles.tile import (
    Compression,
    TileType,
    deserialize_directory,
    deserialize_header,
    tileid_to_zxy,
    zxy_to_tileid,
)
from pmtiles.writer import Writer

from shadowmatch.core.errors import ArchiveError, TileFormatError
from shadowmatch.core.tileformat import FORMAT_VERSION, DecodedTile, decode_tile, verify_tile
from shadowmatch.core.tiles import TileId, TileScheme

__all__ = [
    "REQUIRED_METADATA",
    "ArchiveReader",
    "ArchiveWriter",
    "TileSource",
    "etag_of",
]

REQUIRED_METADATA: tuple[str, ...] = (
    "name",
    "attribution",
    "bounds",
    "zoom",
    "points_per_side",
    "grid_spacing_m",
    "n_az",
    "quantisation",
    "format_version",
    "model_sources",
    "model_crs",
    "height_datum",
    "build_params",
    "build_time",
    "build_id",
)
"""Keys every archive's metadata carries (see docs/tile-format.md §Archive)."""


_tile_key = functools.lru_cache(maxsize=1 << 16)(zxy_to_tileid)
"""``zxy_to_tileid`` memoised: the Hilbert index costs ~10 µs at zoom 19, a dict lookup ~0.1 µs."""


def etag_of(payload: bytes) -> str:
    """Strong ETag of a payload: a quoted content hash (first 128 bits of SHA-256, hex)."""
    return '"' + hashlib.sha256(payload).hexdigest()[:32] + '"'


class TileSource(Protocol):
    """Anything that gives decoded tiles by id: an archive, or the client's on-disk cache."""

    @property
    def scheme(self) -> TileScheme: ...

    def get_decoded(self, tile: TileId) -> DecodedTile | None: ...


class ArchiveWriter:
    """Write an archive atomically. Tiles may be added in any order; they are stored sorted by id.

    ::

        with ArchiveWriter(path, metadata) as w:
            w.add_tile(TileId(19, x, y), payload)
    """

    def __init__(self, path: str | os.PathLike[str], metadata: dict[str, Any]) -> None:
        missing = [k for k in REQUIRED_METADATA if k not in metadata]
        if missing:
            raise ArchiveError(f"archive metadata lacks {', '.join(missing)}")
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.scheme = TileScheme(int(metadata["zoom"]), int(metadata["points_per_side"]))
        self._spool: IO[bytes] = tempfile.TemporaryFile(dir=self.path.parent if self.path.parent.exists() else None)
        self._entries: dict[int, tuple[int, int]] = {}
        self._offset = 0
        self._closed = False

    def add_tile(self, tile: TileId, payload: bytes) -> None:
        """Add one tile's payload (checked: header and checksum must be valid and match ``tile``)."""
        t = self.scheme.check_tile(tile)
        try:
            verify_tile(payload, expect=t)
        except TileFormatError as exc:
            raise ArchiveError(f"refusing to write tile {t}: {exc}") from None
        tid = zxy_to_tileid(t.z, t.x, t.y)
        if tid in self._entries:
            raise ArchiveError(f"tile {t} added twice")
        self._spool.write(payload)
        self._entries[tid] = (self._offset, len(payload))
        self._offset += len(payload)

    def close(self) -> Path:
        """Write the archive and rename it into place; returns its path."""
        if self._closed:
            return self.path
        if not self._entries:
            self.abort()
            raise ArchiveError("an archive needs at least one tile")
        tmp = self.path.with_name(f"{self.path.name}.tmp-{os.getpid()}")
        ids = sorted(self._entries)
        lons, lats = [], []
        for tid in (ids[0], ids[-1]):
            z, x, y = tileid_to_zxy(tid)
            b = self.scheme.tile_bounds(TileId(z, x, y))
            lons += [b[0], b[2]]
            lats += [b[1], b[3]]
        bounds = self.metadata["bounds"]
        try:
            with open(tmp, "wb") as f:
                w = Writer(f)  # type: ignore[no-untyped-call]
                for tid in ids:
                    off, n = self._entries[tid]
                    self._spool.seek(off)
                    w.write_tile(tid, self._spool.read(n))  # type: ignore[no-untyped-call]
                header = {
                    "tile_type": TileType.UNKNOWN,
                    "tile_compression": Compression.NONE,
                    "min_lon_e7": round(bounds[0] * 1e7),
                    "min_lat_e7": round(bounds[1] * 1e7),
                    "max_lon_e7": round(bounds[2] * 1e7),
                    "max_lat_e7": round(bounds[3] * 1e7),
                    "center_zoom": self.scheme.zoom,
                    "center_lon_e7": round((bounds[0] + bounds[2]) / 2 * 1e7),
                    "center_lat_e7": round((bounds[1] + bounds[3]) / 2 * 1e7),
                }
                w.finalize(header, self.metadata)  # type: ignore[no-untyped-call]
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, self.path)
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        finally:
            self._spool.close()
            self._closed = True
        return self.path

    def abort(self) -> None:
        """Drop everything; no file is written."""
        self._spool.close()
        self._closed = True

    def __enter__(self) -> ArchiveWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        if et is None:
            self.close()
        else:
            self.abort()


class ArchiveReader:
    """Read an archive through a memory map; decoded tiles are kept in a bounded LRU (thread-safe).

    ``cache_tiles``: how many decoded tiles to keep (each about 10 MB for 5,000 outdoor points).
    """

    def __init__(self, path: str | os.PathLike[str], *, cache_tiles: int = 64) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise ArchiveError(f"cannot open archive {self.path}: {exc.strerror}") from None
        try:
            self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            self._file.close()
            raise ArchiveError(f"{self.path} is empty, not a PMTiles archive") from None
        try:
            self.header = deserialize_header(self._map[:127])
        except Exception:
            self.close()
            raise ArchiveError(f"{self.path} is not a PMTiles v3 archive") from None
        h = self.header
        try:
            meta_raw = self._map[h["metadata_offset"] : h["metadata_offset"] + h["metadata_length"]]
            if h["internal_compression"] == Compression.GZIP:
                meta_raw = gzip.decompress(meta_raw)
            self.metadata: dict[str, Any] = json.loads(meta_raw)
            self._dir: dict[int, tuple[int, int]] = {}
            self._read_directory(h["root_offset"], h["root_length"], 0)
        except (OSError, ValueError, EOFError, IndexError) as exc:
            self.close()
            raise ArchiveError(f"{self.path}: corrupt PMTiles directory or metadata ({exc})") from None
        missing = [k for k in REQUIRED_METADATA if k not in self.metadata]
        if missing:
            self.close()
            raise ArchiveError(f"{self.path} is not a shadowmatch archive (metadata lacks {', '.join(missing)})")
        if int(self.metadata["format_version"]) != FORMAT_VERSION:
            self.close()
            raise ArchiveError(
                f"{self.path}: tile format version {self.metadata['format_version']} is not supported "
                f"(this code reads version {FORMAT_VERSION})"
            )
        self._scheme = TileScheme(int(self.metadata["zoom"]), int(self.metadata["points_per_side"]))
        self._cache: OrderedDict[TileId, DecodedTile] = OrderedDict()
        self._cache_tiles = max(1, cache_tiles)
        self._lock = threading.Lock()
        self.cache_hits = 0
        self.cache_misses = 0

    def _read_directory(self, offset: int, length: int, depth: int) -> None:
        if depth > 3:
            raise ValueError("directory nesting deeper than 3")
        h = self.header
        for e in deserialize_directory(self._map[offset : offset + length]):
            if e.run_length == 0:
                self._read_directory(h["leaf_directory_offset"] + e.offset, e.length, depth + 1)
            else:
                for i in range(e.run_length):
                    self._dir[e.tile_id + i] = (h["tile_data_offset"] + e.offset, e.length)

    @property
    def scheme(self) -> TileScheme:
        return self._scheme

    def __len__(self) -> int:
        return len(self._dir)

    def tile_ids(self) -> list[TileId]:
        """Every tile in the archive, sorted by PMTiles tile id."""
        return [TileId(*tileid_to_zxy(t)) for t in sorted(self._dir)]

    def __contains__(self, tile: object) -> bool:
        if not isinstance(tile, tuple) or len(tile) != 3:
            return False
        z, x, y = (int(v) for v in tile)
        return 0 <= z <= 30 and 0 <= x < (1 << z) and 0 <= y < (1 << z) and _tile_key(z, x, y) in self._dir

    def get_payload(self, tile: TileId) -> bytes | None:
        """The tile's stored bytes, or None if the archive has no such tile."""
        if tile not in self:
            return None
        off, n = self._dir[_tile_key(*tile)]
        return self._map[off : off + n]

    def get_decoded(self, tile: TileId) -> DecodedTile | None:
        """The decoded tile (from the LRU when it is there), or None if absent.

        Raises :class:`TileFormatError` if the stored tile is corrupt.
        """
        t = TileId(*tile)
        with self._lock:
            hit = self._cache.get(t)
            if hit is not None:
                self._cache.move_to_end(t)
                self.cache_hits += 1
                return hit
        payload = self.get_payload(t)
        if payload is None:
            return None
        decoded = decode_tile(payload, scheme=self._scheme)
        with self._lock:
            self.cache_misses += 1
            self._cache[t] = decoded
            while len(self._cache) > self._cache_tiles:
                self._cache.popitem(last=False)
        return decoded

    def iter_payloads(self) -> Iterator[tuple[TileId, bytes]]:
        """(tile, payload) for every tile, in tile-id order."""
        for t in self.tile_ids():
            p = self.get_payload(t)
            assert p is not None
            yield t, p

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._map.close()
        self._file.close()

    def __enter__(self) -> ArchiveReader:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
