"""Archives of skymask tiles: PMTiles v3 files (one file, HTTP range reads, CDN friendly).

Tile type "unknown" (our own payload, :mod:`shadowmatch.core.tiles.tileformat`), tile compression "none"
(the payload compresses itself), and JSON metadata (:data:`REQUIRED_METADATA`). Written with the
``pmtiles`` package's directory code; read through a memory map with the whole directory parsed once.

Writes are atomic: tiles are spooled to a temporary file next to the target, the archive is written
to ``NAME.tmp-PID`` and renamed over the target only after an fsync, so an interrupted write never
leaves a file that looks valid.
"""

from __future__ import annotations

import contextlib
import errno
import functools
import hashlib
import json
import math
import os
import tempfile
import threading
import zlib
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Protocol

from pmtiles.tile import (
    Compression,
    TileType,
    deserialize_header,
    tileid_to_zxy,
    zxy_to_tileid,
)
from pmtiles.writer import Writer

from shadowmatch.core.errors import ArchiveError, TileFormatError
from shadowmatch.core.tiles.bytesource import ByteSource, FileSource
from shadowmatch.core.tiles.tileformat import FORMAT_VERSIONS, DecodedTile, decode_tile, verify_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = [
    "MAX_ADDRESSED_TILES",
    "MAX_DIRECTORY_BYTES",
    "MAX_METADATA_BYTES",
    "REQUIRED_METADATA",
    "ArchiveReader",
    "ArchiveWriter",
    "ByteSource",
    "TileSource",
    "decoded_tile_bytes",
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


def _write_error(path: Path, doing: str, exc: OSError) -> ArchiveError:
    """The archive error for an OS failure while writing ``path`` (a full disk says so); nothing of the
    archive is left behind when it is raised."""
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why += " (the disk is full: free space or write elsewhere, then run again)"
    return ArchiveError(f"{path}: cannot write the archive ({doing}): {why}; no archive was written")


DEFAULT_CACHE_BYTES = 128 * 2**20
"""What an :class:`ArchiveReader`'s decoded tiles may hold by default [bytes], as the server's
``SHADOWMATCH_CACHE_MB``: a search area's tiles (up to 9 of ~11 MB once matched, for 3,700 outdoor points ×
360 bins), so that a long batch's memory stays bounded."""

def decoded_tile_bytes(tile: DecodedTile) -> int:
    """What a decoded tile holds now [bytes]: its compact arrays (runs, their coefficients, point positions) plus
    whatever it has expanded since (:meth:`~shadowmatch.core.tiles.tileformat.DecodedTile.expanded_bytes`: boundary and
    distance planes, the matcher's skies). The reader's LRU counts this against its byte budget, measured again
    each time the tile is used (a tile grows once matching expands it)."""
    tb = tile.boundaries
    compact = sum(a.nbytes for a in (tb.outdoor, tb.ground_h_m, tb.edges_m, tb.run_counts, tb.run_lengths,
                                     tb.run_edges, tile.point_index, tile.east_m, tile.north_m, tile.lon_deg,
                                     tile.lat_deg, tile._el_pair))
    return int(compact) + tile.expanded_bytes()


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
        try:
            self._spool.write(payload)
        except OSError as exc:
            self.abort()
            raise _write_error(self.path, "spooling its tiles", exc) from None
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
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise _write_error(self.path, "writing it", exc) from None
        except BaseException:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise
        finally:
            self._drop_spool()
        return self.path

    def abort(self) -> None:
        """Drop everything; no file is written."""
        self._drop_spool()

    def _drop_spool(self) -> None:
        # Closing flushes the spool's buffer, which fails on a full disk; the spool is discarded either way, and
        # the error that matters (the write that failed) is raised by the caller.
        with contextlib.suppress(OSError):
            self._spool.close()
        self._closed = True

    def __enter__(self) -> ArchiveWriter:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        if et is None:
            self.close()
        else:
            self.abort()


MAX_DIRECTORY_BYTES = 1 << 28
"""Largest decompressed directory (root or leaf) read: 256 MiB, some 30 million tiles."""
MAX_METADATA_BYTES = 1 << 24
"""Largest decompressed metadata read: 16 MiB."""
MAX_ADDRESSED_TILES = 1 << 26
"""Most tiles a directory may address (runs expanded): 67 million."""

_SECTIONS = (("root directory", "root_offset", "root_length"), ("metadata", "metadata_offset", "metadata_length"),
             ("leaf directories", "leaf_directory_offset", "leaf_directory_length"),
             ("tile data", "tile_data_offset", "tile_data_length"))


class _Corrupt(Exception):
    """A part of the archive that cannot be read; becomes the :class:`ArchiveError` naming file and part."""

    def __init__(self, part: str, problem: str) -> None:
        super().__init__(f"{part}: {problem}")
        self.part = part
        self.problem = problem


def _inflate(buf: bytes, compression: Compression, part: str, limit: int) -> bytes:
    """A section's bytes, decompressed (gzip or none) to at most ``limit`` bytes; :class:`_Corrupt` otherwise."""
    if compression == Compression.NONE:
        return bytes(buf)
    if compression != Compression.GZIP:
        raise _Corrupt(part, f"internal compression {compression.name} is not read here (gzip or none)")
    d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)  # gzip wrapper: its CRC-32 and length are checked
    try:
        out = d.decompress(buf, limit)
    except zlib.error as exc:
        raise _Corrupt(part, f"gzip data does not decompress ({exc})") from None
    if d.unconsumed_tail:
        raise _Corrupt(part, f"decompresses to more than {limit} bytes")
    if not d.eof:
        raise _Corrupt(part, "gzip data is truncated")
    return out


def _varints(data: bytes, part: str) -> Iterator[int]:
    """The unsigned LEB128 varints of ``data`` (at most 64 bits each)."""
    value = shift = 0
    for b in data:
        value |= (b & 0x7F) << shift
        if b & 0x80:
            shift += 7
            if shift >= 64:
                raise _Corrupt(part, "a varint longer than 64 bits")
        else:
            yield value
            value = shift = 0
    if shift:
        raise _Corrupt(part, "ends inside a varint")


def _directory_entries(data: bytes, part: str) -> list[tuple[int, int, int, int]]:
    """PMTiles v3 directory → (tile_id, offset, length, run_length) entries, each field checked for shape."""
    it = _varints(data, part)

    def take() -> int:
        try:
            return next(it)
        except StopIteration:
            raise _Corrupt(part, "ends before its entries do") from None

    n = take()
    if n > len(data):  # every entry takes at least four bytes
        raise _Corrupt(part, f"claims {n} entries in {len(data)} bytes")
    ids: list[int] = []
    last = 0
    for _ in range(n):
        last += take()
        ids.append(last)
    runs = [take() for _ in range(n)]
    lengths = [take() for _ in range(n)]
    offsets: list[int] = []
    for i in range(n):
        v = take()
        if i > 0 and v == 0:
            offsets.append(offsets[i - 1] + lengths[i - 1])
        elif v == 0:
            raise _Corrupt(part, "the first entry has no offset")
        else:
            offsets.append(v - 1)
    if next(it, None) is not None:
        raise _Corrupt(part, "has bytes after its last entry")
    return list(zip(ids, offsets, lengths, runs, strict=True))


def _check_metadata(meta: Any) -> None:
    """The keys the project reads from an archive's metadata, with their types (``_Corrupt`` otherwise)."""
    part = "metadata"
    if not isinstance(meta, dict):
        raise _Corrupt(part, f"is a JSON {type(meta).__name__}, not an object")
    missing = [k for k in REQUIRED_METADATA if k not in meta]
    if missing:
        raise _Corrupt(part, f"lacks {', '.join(missing)}: not a shadowmatch archive")

    def integer(key: str, lo: int, hi: int) -> None:
        v = meta[key]
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise _Corrupt(part, f"{key} must be an integer in [{lo}, {hi}], got {str(v)[:40]!r}")

    integer("format_version", 0, 1 << 16)
    if meta["format_version"] not in FORMAT_VERSIONS:
        raise _Corrupt(part, f"tile format version {meta['format_version']} is not supported "
                             f"(this code reads versions {', '.join(map(str, FORMAT_VERSIONS))})")
    integer("zoom", 0, 30)
    integer("points_per_side", 2, 1 << 16)
    integer("n_az", 1, 1 << 16)
    g = meta["grid_spacing_m"]
    if isinstance(g, bool) or not isinstance(g, int | float) or not (math.isfinite(g) and g > 0):
        raise _Corrupt(part, f"grid_spacing_m must be a positive number, got {str(g)[:40]!r}")
    b = meta["bounds"]
    if not (isinstance(b, list) and len(b) == 4 and all(isinstance(v, int | float) and not isinstance(v, bool)
                                                       and math.isfinite(v) for v in b)
            and -180 <= b[0] <= b[2] <= 180 and -90 <= b[1] <= b[3] <= 90):
        raise _Corrupt(part, f"bounds must be [min_lon, min_lat, max_lon, max_lat] in degrees, got {str(b)[:80]}")
    for key in ("name", "build_id"):
        if not isinstance(meta[key], str):
            raise _Corrupt(part, f"{key} must be a string, got {str(meta[key])[:40]!r}")


class ArchiveReader:
    """Read an archive through a memory map; decoded tiles are kept in a bounded LRU (thread-safe).

    ``source``: a path (memory-mapped, :class:`~shadowmatch.core.tiles.bytesource.FileSource`) or any
    :class:`~shadowmatch.core.tiles.bytesource.ByteSource` (e.g. the server's HTTP range reader).
    ``cache_tiles``: how many decoded tiles to keep; ``cache_bytes``: what they may hold at most
    (:func:`decoded_tile_bytes`, measured again at each use: ~15 MB once matched for 5,000 outdoor points × 360
    bins; default :data:`DEFAULT_CACHE_BYTES`; None: no byte bound). Whichever is reached first evicts the least recently used tile (the last one used is always
    kept); an evicted tile is decoded again from its payload when next asked for.

    Opening checks everything but the tile payloads: the header and that its sections lie inside the
    file, the metadata (JSON, the keys and types the project reads), every directory entry (at the
    metadata's zoom, inside the tile data, runs bounded, the count the header gives). A file that fails
    raises :class:`ArchiveError` naming the file and the part (``header``, ``root directory``, ``leaf
    directory at …``, ``metadata``); no other exception escapes. Tile payloads are checked when read
    (:func:`~shadowmatch.core.tiles.tileformat.verify_tile`, :func:`~shadowmatch.core.tiles.tileformat.decode_tile`:
    :class:`TileFormatError`).
    """

    def __init__(self, source: str | os.PathLike[str] | ByteSource, *, cache_tiles: int = 64,
                 cache_bytes: int | None = DEFAULT_CACHE_BYTES) -> None:
        self.path: Path | str  # a local path, or the URL of a remote source
        if isinstance(source, ByteSource):
            self._src: ByteSource = source
            self.path = Path(source.name) if "://" not in source.name else source.name
        else:
            self._src = FileSource(source)
            self.path = Path(source)
        try:
            self._open()
        except _Corrupt as exc:
            self.close()
            raise ArchiveError(f"{self.path}: corrupt PMTiles {exc.part}: {exc.problem}") from None
        except ArchiveError:  # the source's own (a network failure, a closed source): already says what
            self.close()
            raise
        except Exception as exc:  # the last resort: whatever a damaged file trips, name it
            self.close()
            raise ArchiveError(f"{self.path}: cannot read the archive ({type(exc).__name__}: {exc})") from None
        self._scheme = TileScheme(int(self.metadata["zoom"]), int(self.metadata["points_per_side"]))
        self._cache: OrderedDict[TileId, tuple[DecodedTile, int]] = OrderedDict()
        self._cache_tiles = max(1, cache_tiles)
        self._cache_bytes_max = cache_bytes
        self._cache_bytes = 0
        self._lock = threading.Lock()
        self.cache_hits = 0
        self.cache_misses = 0

    @property
    def source(self) -> ByteSource:
        """Where the bytes come from (:mod:`shadowmatch.core.tiles.bytesource`)."""
        return self._src

    def _read(self, offset: int, length: int) -> bytes:
        return self._src.read(offset, length)

    def _open(self) -> None:
        size = self._src.size
        head = self._read(0, min(size, 16384))  # the header, and with it (usually) the root directory
        if size < 127 or head[:7] != b"PMTiles":
            raise _Corrupt("header", "not a PMTiles archive (no PMTiles magic in its first 127 bytes)")
        try:
            self.header = deserialize_header(head[:127])
        except Exception as exc:  # pmtiles' own errors, ValueError for unknown enums
            raise _Corrupt("header", f"not a PMTiles v3 header ({type(exc).__name__}: {exc})") from None
        h = self.header
        for name, off_key, len_key in _SECTIONS:
            off, n = int(h[off_key]), int(h[len_key])  # type: ignore[literal-required]
            if off + n > size:
                raise _Corrupt("header", f"its {name} section (bytes {off}..{off + n}) lies beyond the end of "
                                         f"the file ({size} bytes): truncated or corrupt")
        meta_raw = _inflate(self._section(head, h["metadata_offset"], h["metadata_length"]),
                            h["internal_compression"], "metadata", MAX_METADATA_BYTES)
        try:
            meta = json.loads(meta_raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise _Corrupt("metadata", f"is not JSON ({type(exc).__name__}: {str(exc)[:120]})") from None
        _check_metadata(meta)
        self.metadata: dict[str, Any] = meta
        zoom = int(meta["zoom"])
        self._first_id = zxy_to_tileid(zoom, 0, 0)
        self._end_id = zxy_to_tileid(zoom + 1, 0, 0)
        self._dir: dict[int, tuple[int, int]] = {}
        self._head = head
        self._read_directory(h["root_offset"], h["root_length"], 0, "root directory")
        del self._head
        want = int(h["addressed_tiles_count"])
        if want and want != len(self._dir):
            raise _Corrupt("header", f"addresses {want} tiles, its directories {len(self._dir)}")

    def _section(self, head: bytes, offset: int, length: int) -> bytes:
        """Bytes ``offset..offset + length``: from the first read when it holds them, else read."""
        if offset + length <= len(head):
            return head[offset : offset + length]
        return self._read(offset, length)

    def _read_directory(self, offset: int, length: int, depth: int, part: str) -> None:
        if depth > 3:
            raise _Corrupt(part, "directories nest deeper than 3 levels")
        h = self.header
        data = _inflate(self._section(self._head, offset, length), h["internal_compression"], part,
                        MAX_DIRECTORY_BYTES)
        leaf_end, tiles_end = h["leaf_directory_length"], h["tile_data_length"]
        for tile_id, off, n, run in _directory_entries(data, part):
            if run == 0:  # a leaf directory
                if off + n > leaf_end:
                    raise _Corrupt(part, f"a leaf directory at {off}..{off + n} lies outside the leaf section "
                                         f"({leaf_end} bytes)")
                self._read_directory(h["leaf_directory_offset"] + off, n, depth + 1,
                                     f"leaf directory at byte {h['leaf_directory_offset'] + off}")
                continue
            if off + n > tiles_end:
                raise _Corrupt(part, f"tile id {tile_id}: bytes {off}..{off + n} lie outside the tile data "
                                     f"({tiles_end} bytes)")
            if not (self._first_id <= tile_id and tile_id + run <= self._end_id):
                raise _Corrupt(part, f"tile id {tile_id} (run of {run}) is not at the metadata's zoom "
                                     f"{self.metadata['zoom']}")
            if len(self._dir) + run > MAX_ADDRESSED_TILES:
                raise _Corrupt(part, f"addresses more than {MAX_ADDRESSED_TILES} tiles")
            for i in range(run):
                self._dir[tile_id + i] = (h["tile_data_offset"] + off, n)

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

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called: reads then raise :class:`ArchiveError`."""
        return bool(self._src.closed)

    def payload_span(self, tile: TileId) -> tuple[int, int] | None:
        """(offset, length) [bytes] of the tile's payload in the archive, or None if it holds no such tile."""
        if not isinstance(tile, tuple) or len(tile) != 3:
            return None
        z, x, y = tile
        if not (type(z) is int and type(x) is int and type(y) is int):
            z, x, y = int(z), int(x), int(y)
        if not (0 <= z <= 30 and 0 <= x < (1 << z) and 0 <= y < (1 << z)):
            return None
        return self._dir.get(_tile_key(z, x, y))

    def get_payload(self, tile: TileId) -> bytes | None:
        """The tile's stored bytes, or None if the archive has no such tile (:class:`ArchiveError` once closed)."""
        span = self.payload_span(tile)
        return None if span is None else self._src.read(*span)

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
                cost = decoded_tile_bytes(hit[0])  # it may have grown since it was last counted
                if cost != hit[1]:
                    self._cache[t] = (hit[0], cost)
                    self._cache_bytes += cost - hit[1]
                    self._evict()
                return hit[0]
        payload = self.get_payload(t)
        if payload is None:
            return None
        decoded = decode_tile(payload, scheme=self._scheme)
        cost = decoded_tile_bytes(decoded)
        with self._lock:
            self.cache_misses += 1
            old = self._cache.pop(t, None)
            if old is not None:
                self._cache_bytes -= old[1]
            self._cache[t] = (decoded, cost)
            self._cache_bytes += cost
            self._evict()
        return decoded

    def _evict(self) -> None:
        """Drop least recently used tiles (never the last one used) until the count and the bytes fit (with the
        lock held)."""
        limit = self._cache_bytes_max
        while len(self._cache) > 1 and (len(self._cache) > self._cache_tiles
                                        or (limit is not None and self._cache_bytes > limit)):
            _, (_, c) = self._cache.popitem(last=False)
            self._cache_bytes -= c

    @property
    def cache_bytes(self) -> int:
        """What the decoded tiles in the LRU may hold at most [bytes] (:func:`decoded_tile_bytes` each)."""
        return self._cache_bytes

    @property
    def cache_len(self) -> int:
        """Decoded tiles in the LRU."""
        return len(self._cache)

    def iter_payloads(self) -> Iterator[tuple[TileId, bytes]]:
        """(tile, payload) for every tile, in tile-id order."""
        for t in self.tile_ids():
            p = self.get_payload(t)
            assert p is not None
            yield t, p

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._src.close()

    def __enter__(self) -> ArchiveReader:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
