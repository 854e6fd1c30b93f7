"""Skymask tile payload, format versions 1, 2 and 3: a pure codec (bytes in, arrays out, no I/O).

The format is specified byte by byte in ``docs/tile-format.md``; this module implements it. A tile
holds, for the N × N grid points of one Web Mercator tile, which points are outdoors, each outdoor
point's ground height, and its building boundary as runs of azimuth bins won by one building edge,
against a per-tile table of edges (3D segments in the tile's local frame, see
:mod:`shadowmatch.core.tiles.tiling`). Elevations and edge distances are evaluated from that geometry on
decoding (:mod:`shadowmatch.core.tiles.edges`), so they come out exact up to the coordinate quantum.

Typical use::

    payload = encode_tile(boundaries)           # TileBoundaries -> bytes
    tile = decode_tile(payload)                 # bytes -> DecodedTile (el_deg, dist_m, ...)
"""

from __future__ import annotations

import functools
import struct
import zlib
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import zstandard
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import (
    BadMagicError,
    ChecksumError,
    InputError,
    TileFormatError,
    TruncatedTileError,
    UnsupportedVersionError,
)
from shadowmatch.core.tiles import envelope, fastdecode, runpredict
from shadowmatch.core.tiles.edges import (
    OPEN_SKY,
    bin_centers_deg,
    run_dist_coefficients,
    run_el_coefficients,
    runs_from_bin_edges,
)
from shadowmatch.core.tiles.fastatan import atan_deg_inplace
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = [
    "FORMAT_VERSION",
    "FORMAT_VERSIONS",
    "HEADER_SIZE",
    "MAGIC",
    "SECTION_NAMES",
    "DecodedTile",
    "TileBoundaries",
    "TileHeader",
    "decode_tile",
    "encode_tile",
    "read_header",
    "section_sizes",
    "verify_tile",
]

MAGIC = b"SMSK"
"""First four bytes of every payload."""
FORMAT_VERSION = 1
"""The version this module writes by default."""
FORMAT_VERSIONS = (1, 2, 3)
"""The versions this module reads and writes: 2 stores each run's end as its difference from a prediction
(:mod:`shadowmatch.core.tiles.runpredict`) instead of its length (docs/tile-format.md §7); 3 stores no runs, only
what the envelope of the winners of the point above gets wrong (:mod:`shadowmatch.core.tiles.envelope`, §9)."""
_FRAME = struct.Struct("<6d")
_MAX_FRAME_Q = 1e12
"""Largest magnitude of a prediction-frame value [quanta] a reader accepts (a tile frame spans < 10,000 km)."""
_HEADER = struct.Struct("<4sHHB3xIIHHIiIIIII")
HEADER_SIZE = _HEADER.size
"""Bytes before the compressed body (52)."""
_CRC = struct.Struct("<I")
MAX_EDGES = 65534
AZIMUTH_ORDER_MIN_EDGES = 513
"""From this many used edges on, the encoder numbers a tile's edges by azimuth instead of by first use (fewer bytes
there: docs/tile-format.md §3; the decoder does not depend on the order)."""
DEFAULT_QUANTUM_M = 0.001
_MAX_RAW = 256 * 1024 * 1024
MAX_BINS = 1 << 28
"""The most bins (``n_outdoor · n_az``) a tile may hold: 268,435,456, a GiB of float32 elevations, what a decoder
allocates for its outputs (docs/tile-format.md §4). A real build's tile holds about 1.4 million."""



@dataclass(frozen=True)
class TileHeader:
    """The fixed-size header of a payload (see docs/tile-format.md, table 1)."""

    version: int
    flags: int
    tile: TileId
    points_per_side: int
    n_az: int
    quantum_um: int
    height_above_ground_q: int
    n_outdoor: int
    n_edges: int
    n_runs: int
    body_len: int
    raw_len: int

    @property
    def quantum_m(self) -> float:
        """Coordinate quantum [m]."""
        return self.quantum_um * 1e-6

    @property
    def height_above_ground_m(self) -> float:
        """Height of the candidate points above the ground [m]."""
        return self.height_above_ground_q * self.quantum_m


@dataclass(frozen=True, eq=False)
class TileBoundaries:
    """Everything one tile stores, as arrays.

    Shapes: ``outdoor`` (N*N,) bool, row-major from the NW corner; ``ground_h_m`` (n_outdoor,) float64
    ground height of each outdoor point in the model's vertical datum [m]; ``edges_m`` (n_edges, 6)
    float64 x1, y1, z1, x2, y2, z2 in the tile's local frame [m]; ``run_counts`` (n_outdoor,),
    ``run_lengths`` (n_runs,) in bins and ``run_edges`` (n_runs,) index into ``edges_m`` or −1 for
    open sky, all int64. Each outdoor point's runs start at bin 0 and add up to ``n_az`` bins.
    """

    tile: TileId
    points_per_side: int
    n_az: int
    height_above_ground_m: float
    outdoor: NDArray[np.bool_]
    ground_h_m: F64
    edges_m: F64
    run_counts: I64
    run_lengths: I64
    run_edges: I64
    quantum_m: float = DEFAULT_QUANTUM_M

    @classmethod
    def from_bin_edges(
        cls,
        tile: TileId,
        points_per_side: int,
        height_above_ground_m: float,
        outdoor: NDArray[np.bool_],
        ground_h_m: F64,
        edges_m: F64,
        bin_edge: I64,
        quantum_m: float = DEFAULT_QUANTUM_M,
    ) -> TileBoundaries:
        """From a kernel's winning edge per outdoor point and bin: ``bin_edge`` (n_outdoor, n_az)."""
        bin_edge = np.asarray(bin_edge, dtype=np.int64)
        counts, lengths, run_edges = runs_from_bin_edges(bin_edge)
        return cls(
            tile=tile,
            points_per_side=points_per_side,
            n_az=int(bin_edge.shape[1]),
            height_above_ground_m=float(height_above_ground_m),
            outdoor=np.asarray(outdoor, dtype=bool),
            ground_h_m=np.asarray(ground_h_m, dtype=np.float64),
            edges_m=np.asarray(edges_m, dtype=np.float64).reshape(-1, 6),
            run_counts=counts,
            run_lengths=lengths,
            run_edges=run_edges,
            quantum_m=quantum_m,
        )

    @property
    def n_outdoor(self) -> int:
        return int(self.outdoor.sum())

    def validate(self) -> None:
        """Raise :class:`InputError` unless the arrays are consistent with each other."""
        n = self.points_per_side
        if self.outdoor.shape != (n * n,):
            raise InputError(f"outdoor must have shape ({n * n},), got {self.outdoor.shape}")
        n_out = self.n_outdoor
        if self.ground_h_m.shape != (n_out,) or self.run_counts.shape != (n_out,):
            raise InputError("ground_h_m and run_counts need one value per outdoor point")
        if not np.all(np.isfinite(self.ground_h_m)) or not np.all(np.isfinite(self.edges_m)):
            raise InputError("ground heights and edge coordinates must be finite")
        if not 1 <= self.n_az <= 65535:
            raise InputError(f"n_az must be in [1, 65535], got {self.n_az}")
        if int(self.run_counts.sum()) != len(self.run_lengths) or len(self.run_lengths) != len(self.run_edges):
            raise InputError("run_counts must add up to the number of runs")
        if (len(self.run_lengths) and self.run_lengths.min() < 1) or (n_out and self.run_counts.min() < 1):
            raise InputError("every run is at least one bin and every outdoor point has a run")
        if n_out and not np.all(np.add.reduceat(self.run_lengths, _starts(self.run_counts)) == self.n_az):
            raise InputError(f"each outdoor point's runs must add up to n_az = {self.n_az} bins")
        if len(self.run_edges) and (self.run_edges.min() < OPEN_SKY or self.run_edges.max() >= len(self.edges_m)):
            raise InputError("run_edges must index edges_m or be -1 (open sky)")

    def point_index(self) -> I64:
        """Row-major grid index of each outdoor point: (n_outdoor,)."""
        return np.flatnonzero(self.outdoor).astype(np.int64)


def _starts(counts: I64) -> I64:
    return np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)


# --- byte-level helpers ----------------------------------------------------------------------------


def _planes(values: NDArray[np.uint64], width: int) -> bytes:
    """Little-endian unsigned ints of ``width`` bytes, split into byte planes (all low bytes first)."""
    dt = {1: "<u1", 2: "<u2", 4: "<u4"}[width]
    a = np.ascontiguousarray(values.astype(dt))
    return a.view(np.uint8).reshape(-1, width).T.tobytes()


def _unplanes(buf: memoryview, count: int, width: int) -> NDArray[np.int64]:
    """The inverse of :func:`_planes`, as int64: the planes combined by shifts (contiguous passes; a
    transposing copy of the byte planes moves one byte at a time and is about 6x slower)."""
    b = np.frombuffer(buf, dtype=np.uint8, count=count * width).reshape(width, count)
    v: NDArray[np.int64] = b[width - 1].astype(np.int64)
    for i in range(width - 2, -1, -1):
        v <<= 8
        v |= b[i]
    return v


def _zigzag(v: I64) -> NDArray[np.uint64]:
    return ((v << 1) ^ (v >> 63)).astype(np.uint64)


def _unzigzag(u: I64) -> I64:
    return (u >> 1) ^ -(u & 1)


def _delta(v: I64) -> I64:
    return np.diff(v, prepend=np.int64(0)) if len(v) else v


def _quantise(values_m: F64, quantum_m: float, what: str) -> I64:
    q = np.rint(np.asarray(values_m, dtype=np.float64) / quantum_m)
    if len(q) and np.max(np.abs(q)) >= 2**31 - 1:
        raise InputError(f"{what} out of range for a quantum of {quantum_m} m (|value| < {2**31 * quantum_m:.0f} m)")
    return q.astype(np.int64)


def _raw_len(n_side: int, n_outdoor: int, n_edges: int, n_runs: int, version: int = 1) -> int:
    """The body's length; for version 3 its fixed part (the rest is 2 bytes per new edge, 6 per exception)."""
    if version == 3:
        return (n_side * n_side + 7) // 8 + 4 * n_outdoor + 24 * n_edges + _FRAME.size + 4 * n_outdoor
    common = (n_side * n_side + 7) // 8 + 4 * n_outdoor + 24 * n_edges + 2 * n_outdoor + 2 * n_runs
    if version == 1:
        return common + 2 * n_runs  # + run lengths
    return common + _FRAME.size + 2 * (n_runs - n_outdoor)  # + prediction frame, residuals


# --- encoding --------------------------------------------------------------------------------------


def _azimuth_order(edges_m: F64, quantum_m: float) -> I64:
    """The order of ``edges_m`` by the azimuth of their midpoints from the tile frame's origin (in whole µrad), then
    by their distance (in quanta), then as given: computed from the quantised coordinates that the tile stores.

    A point's runs go round the horizon in azimuth, and neighbouring points see mostly the same edges, so numbered
    this way the run edges of a point rise with its bins and those of its neighbours repeat them; by first use,
    the numbers of a dense tile's far edges are scattered over the whole table."""
    q = np.rint(edges_m / quantum_m)
    mx = 0.5 * (q[:, 0] + q[:, 3])
    my = 0.5 * (q[:, 1] + q[:, 4])
    az_urad = np.floor(np.arctan2(mx, my) * 1e6)
    dist_q = np.rint(np.hypot(mx, my))
    return np.lexsort((np.arange(len(edges_m)), dist_q, az_urad))


def encode_tile(tb: TileBoundaries, *, level: int = 19, version: int = FORMAT_VERSION) -> bytes:
    """Encode a tile (docs/tile-format.md) in format ``version`` (1, 2 or 3). Deterministic: the same arrays give
    the same bytes.

    Edges that no run uses are dropped and the rest renumbered: by first use, or, in a tile that uses at least
    :data:`AZIMUTH_ORDER_MIN_EDGES` of them, by azimuth (:func:`_azimuth_order`). Version 2 stores each run's end
    as its difference from the end predicted from the edges (far fewer bytes on real models; decoding predicts).
    Version 3 stores each point's new edges and the bins where the envelope of the winners above it is wrong
    (fewer still).
    """
    sections, n_edges, quantum_um, hag_q = _body_sections(tb, version)
    raw = b"".join(part for _, part in sections)
    assert version == 3 or len(raw) == _raw_len(tb.points_per_side, tb.n_outdoor, n_edges, len(tb.run_lengths), version)
    body = zstandard.ZstdCompressor(level=level, write_content_size=True, write_checksum=False).compress(raw)
    t = tb.tile
    header = _HEADER.pack(
        MAGIC, version, 0, t.z, t.x, t.y, tb.points_per_side, tb.n_az, quantum_um, hag_q,
        tb.n_outdoor, n_edges, len(tb.run_lengths), len(body), len(raw),
    )
    blob = header + body
    return blob + _CRC.pack(zlib.crc32(blob))


SECTION_NAMES = ("outdoor mask", "ground heights", "edge table", "run counts", "run lengths", "prediction frame",
                 "run-end residuals", "run edges", "new-edge counts", "new edges", "exception counts",
                 "exception bins", "exception lengths", "exception edges")
"""The body's sections (docs/tile-format.md §3, §7, §9), as :func:`section_sizes` names them; version 1 has no
prediction frame and no residuals, version 2 no run lengths, version 3 a prediction frame and the six sections
after ``run edges`` instead of runs."""


def section_sizes(tb: TileBoundaries, *, level: int = 19, version: int = FORMAT_VERSION) -> dict[str, tuple[int, int]]:
    """Where a tile's bytes go: for each section of its body in format ``version``, ``(raw bytes, bytes compressed
    alone at zstd ``level``)``. The tile compresses its whole body as one frame, so the compressed sizes are an
    estimate of each section's share (zstd also matches across sections), not a split of the payload."""
    sections, _, _, _ = _body_sections(tb, version)
    cctx = zstandard.ZstdCompressor(level=level, write_content_size=False, write_checksum=False)
    return {name: (len(part), len(cctx.compress(part))) for name, part in sections}


def _body_sections(tb: TileBoundaries, version: int) -> tuple[list[tuple[str, bytes]], int, int, int]:
    """The uncompressed body of :func:`encode_tile`, section by section (``SECTION_NAMES``), with the tile's edge
    count, quantum [µm] and point height [quanta] for its header."""
    if version not in FORMAT_VERSIONS:
        raise InputError(f"tile format version must be one of {FORMAT_VERSIONS}, got {version!r}")
    tb.validate()
    if tb.n_outdoor * tb.n_az > MAX_BINS:
        raise InputError(f"a tile may hold at most {MAX_BINS:,} bins (n_outdoor · n_az), this one "
                         f"{tb.n_outdoor * tb.n_az:,}: use fewer azimuth bins or smaller tiles")
    quantum_um = round(tb.quantum_m * 1e6)
    if not 1 <= quantum_um <= 1_000_000:
        raise InputError(f"quantum must be in [1 µm, 1 m], got {tb.quantum_m} m")
    q_m = quantum_um * 1e-6
    used = tb.run_edges[tb.run_edges >= 0]
    # by first use: each edge's first run (ufunc.at, a fourth of np.unique's sort on real tiles' runs)
    first = np.full(max(1, len(tb.edges_m)), len(used), dtype=np.int64)
    np.minimum.at(first, used, np.arange(len(used), dtype=np.int64))
    kept = np.flatnonzero(first < len(used))
    kept = kept[np.argsort(first[kept])]
    if len(kept) >= AZIMUTH_ORDER_MIN_EDGES:
        kept = kept[_azimuth_order(tb.edges_m[kept], q_m)]
    remap = np.full(max(1, len(tb.edges_m)), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept), dtype=np.int64)
    run_ids = np.where(tb.run_edges >= 0, remap[np.maximum(tb.run_edges, 0)], OPEN_SKY) + 1
    edges = tb.edges_m[kept] if len(kept) else np.zeros((0, 6))
    n_edges = len(edges)
    if n_edges > MAX_EDGES:
        raise InputError(f"a tile may use at most {MAX_EDGES} distinct edges, this one uses {n_edges}")
    if tb.run_counts.max(initial=0) > 65535:
        raise InputError("a point may have at most 65535 runs")

    ground_q = _quantise(tb.ground_h_m, q_m, "ground height")
    edges_q = _quantise(edges.reshape(-1), q_m, "edge coordinate").reshape(-1, 6)
    hag_q = round(tb.height_above_ground_m / q_m)
    sections = [
        ("outdoor mask", np.packbits(tb.outdoor.astype(np.uint8)).tobytes()),
        ("ground heights", _planes(_zigzag(_delta(ground_q)), 4)),
        ("edge table", b"".join(_planes(_zigzag(_delta(edges_q[:, c])), 4) for c in range(6))),
        ("run counts", _planes(tb.run_counts.astype(np.uint64), 2)),
    ]
    if version == 3:
        sections.pop()  # (no run counts)
        sections += _v3_streams(tb, q_m, ground_q, hag_q, edges_q, run_ids - 1, n_edges)
        return sections, n_edges, quantum_um, hag_q
    if version == 1:
        sections.append(("run lengths", _planes(tb.run_lengths.astype(np.uint64), 2)))
    else:
        frame, residuals = _v2_run_ends(tb, q_m, ground_q, hag_q, edges_q, run_ids - 1)
        sections += [("prediction frame", frame), ("run-end residuals", residuals)]
    sections.append(("run edges", _run_ids_section(run_ids, n_edges, version)))
    return sections, n_edges, quantum_um, hag_q


INTERLEAVED_IDS_MIN_EDGES = 256
"""A version 2 tile with at least this many edges stores its run edges as whole little-endian 2-byte values, not
as byte planes: where the ids need both bytes, zstd then matches a repeated sequence of ids once instead of once
per plane (docs/tile-format.md §7, "Run edges")."""


def _run_ids_section(run_ids: I64, n_edges: int, version: int) -> bytes:
    """Section 6: the run edges (+1, 0 = open sky) as byte planes, or in version 2 with at least
    :data:`INTERLEAVED_IDS_MIN_EDGES` edges as whole little-endian 2-byte values."""
    if version >= 2:
        return _ids_section(run_ids, n_edges)
    return _planes(run_ids.astype(np.uint64), 2)


def _read_run_ids(buf: memoryview, h: TileHeader) -> I64:
    """The inverse of :func:`_run_ids_section`: the run edges, −1 for open sky."""
    ids = _read_ids(buf, h.n_runs, h.n_edges) if h.version >= 2 else _unplanes(buf, h.n_runs, 2)
    ids -= 1  # (in place: a tile's runs are up to millions, and each new array costs its page faults)
    return ids


def _read_residuals(buf: memoryview, count: int) -> NDArray[np.int32]:
    """Version 2's run-end residuals (section 5b: zigzag, 2-byte planes) as int32, computed in place: they are
    within ±n_az/2, and a tile's million residuals took 8.6x as long through int64 temporaries."""
    b = np.frombuffer(buf, dtype=np.uint8, count=2 * count).reshape(2, count)
    u: NDArray[np.int32] = b[1].astype(np.int32)
    u <<= 8
    u |= b[0]
    sign = u & 1
    np.negative(sign, out=sign)
    u >>= 1
    u ^= sign
    return u


def _v2_run_ends(tb: TileBoundaries, q_m: float, ground_q: I64, hag_q: int, edges_q: I64, ids: I64) -> list[bytes]:
    """Version 2's sections 5a and 5b: the prediction frame and the runs' residuals."""
    if tb.n_az > 32767:
        raise InputError(f"format version 2 needs n_az <= 32767 (residuals in 2 bytes), got {tb.n_az}")
    frame, px, py, pz = _frame_inputs(tb, q_m, ground_q, hag_q)
    res = runpredict.residuals(edges_q.astype(np.float64), px, py, pz, tb.run_counts, tb.run_lengths, ids, tb.n_az)
    return [_FRAME.pack(*frame), _planes(_zigzag(res), 2)]


def _frame_inputs(tb: TileBoundaries, q_m: float, ground_q: I64, hag_q: int) -> tuple[F64, F64, F64, F64]:
    """The prediction frame through the grid's corners and the outdoor points' positions from it, in quanta."""
    _, _, east, north = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
    frame = runpredict.prediction_frame(east, north, tb.points_per_side, q_m)
    px, py = runpredict.frame_positions(frame, tb.point_index(), tb.points_per_side)
    return frame, px, py, (ground_q + hag_q).astype(np.float64)


def _v3_streams(tb: TileBoundaries, q_m: float, ground_q: I64, hag_q: int, edges_q: I64, ids: I64,
                n_edges: int) -> list[tuple[str, bytes]]:
    """Version 3's sections after the edge table: the prediction frame, then the envelope's streams (§9)."""
    frame, px, py, pz = _frame_inputs(tb, q_m, ground_q, hag_q)
    st = envelope.encode(edges_q.astype(np.float64), px, py, pz, tb.point_index(), tb.points_per_side, tb.n_az,
                         tb.run_counts, tb.run_lengths, ids)
    if st.new_counts.max(initial=0) > 65535 or st.exc_counts.max(initial=0) > 65535:
        raise InputError("a point may have at most 65535 new edges and 65535 exceptions")
    return [("prediction frame", _FRAME.pack(*frame)),
            ("new-edge counts", _planes(st.new_counts.astype(np.uint64), 2)),
            ("new edges", _ids_section(st.new_edges, n_edges)),
            ("exception counts", _planes(st.exc_counts.astype(np.uint64), 2)),
            ("exception bins", _planes(st.exc_bin.astype(np.uint64), 2)),
            ("exception lengths", _planes(st.exc_len.astype(np.uint64), 2)),
            ("exception edges", _ids_section(st.exc_edge + 1, n_edges))]


def _ids_section(ids: I64, n_edges: int) -> bytes:
    """Edge ids as byte planes of 2-byte values, or from :data:`INTERLEAVED_IDS_MIN_EDGES` edges on as whole
    little-endian 2-byte values."""
    if n_edges >= INTERLEAVED_IDS_MIN_EDGES:
        return np.ascontiguousarray(ids, dtype="<u2").tobytes()
    return _planes(np.asarray(ids).astype(np.uint64), 2)


def _read_ids(buf: memoryview, count: int, n_edges: int) -> I64:
    """The inverse of :func:`_ids_section`."""
    if n_edges >= INTERLEAVED_IDS_MIN_EDGES:
        out: I64 = np.frombuffer(buf, dtype="<u2", count=count).astype(np.int64)
        return out
    return _unplanes(buf, count, 2)


# --- decoding --------------------------------------------------------------------------------------


def read_header(payload: bytes | memoryview) -> TileHeader:
    """Parse and check the header; raises the specific :class:`TileFormatError` subclass."""
    buf = memoryview(payload)
    if len(buf) < 6:
        raise TruncatedTileError(f"payload of {len(buf)} bytes is too short for a tile header")
    if bytes(buf[:4]) != MAGIC:
        raise BadMagicError(f"not a shadowmatch tile: magic is {bytes(buf[:4])!r}, expected {MAGIC!r}")
    version = int.from_bytes(buf[4:6], "little")
    if version not in FORMAT_VERSIONS:
        raise UnsupportedVersionError(
            f"tile format version {version} is not supported (this code reads versions "
            f"{', '.join(map(str, FORMAT_VERSIONS))})"
        )
    if len(buf) < HEADER_SIZE + _CRC.size:
        raise TruncatedTileError(f"payload of {len(buf)} bytes is shorter than the {HEADER_SIZE}-byte header")
    (_, version, flags, z, x, y, n_side, n_az, quantum_um, hag_q, n_out, n_edges, n_runs, body_len, raw_len) = (
        _HEADER.unpack_from(buf, 0)
    )
    expected = HEADER_SIZE + body_len + _CRC.size
    if len(buf) < expected:
        raise TruncatedTileError(f"payload is {len(buf)} bytes but its header says {expected}")
    if len(buf) > expected:
        raise TileFormatError(f"payload has {len(buf) - expected} trailing bytes after the checksum")
    (crc,) = _CRC.unpack_from(buf, expected - _CRC.size)
    if zlib.crc32(buf[: expected - _CRC.size]) != crc:
        raise ChecksumError(f"tile {z}/{x}/{y}: checksum mismatch, the payload is corrupt")
    if flags != 0:
        raise UnsupportedVersionError(f"tile flags {flags:#x} are not supported by format version {version}")
    if z > 30 or x >= (1 << z) or y >= (1 << z) or n_side < 2 or n_az < 1 or quantum_um < 1:
        raise TileFormatError(f"header values out of range (z={z}, x={x}, y={y}, N={n_side}, n_az={n_az})")
    fixed = _raw_len(n_side, n_out, n_edges, n_runs, version)
    if n_out * n_az > MAX_BINS:
        raise TileFormatError(f"header: {n_out:,} outdoor points × {n_az:,} bins is more than the {MAX_BINS:,} bins a "
                              "tile may hold")
    if (n_out > n_side * n_side or (version >= 2 and n_runs < n_out) or raw_len > _MAX_RAW
            or (version == 3 and n_runs > n_out * n_az)
            or (raw_len != fixed if version < 3 else raw_len < fixed or (raw_len - fixed) % 2)):
        raise TileFormatError("header counts are inconsistent with each other")
    _check_frame(buf[HEADER_SIZE : HEADER_SIZE + body_len], raw_len, f"{z}/{x}/{y}")
    return TileHeader(
        version, flags, TileId(z, x, y), n_side, n_az, quantum_um, hag_q, n_out, n_edges, n_runs, body_len, raw_len
    )


def _check_frame(body: memoryview, raw_len: int, name: str) -> None:
    """The body must be exactly one zstd frame that declares ``raw_len`` as its content size (docs/tile-format.md
    §3), read without inflating anything (the frame header by python-zstandard, the 3-byte block headers of
    RFC 8878 §3.1.1.2 walked here): a frame that declares more (a decompression bomb) or nothing, or bytes after
    the frame, are refused here, in :func:`verify_tile` as in :func:`decode_tile`."""
    try:
        head = bytes(body[:18])  # a frame header is at most 18 bytes
        declared = zstandard.get_frame_parameters(head).content_size
        at = zstandard.frame_header_size(head)
    except zstandard.ZstdError as exc:
        raise TileFormatError(f"tile {name}: the body is not a zstd frame ({exc})") from None
    if declared != raw_len:
        said = "no content size" if declared == zstandard.CONTENTSIZE_UNKNOWN else f"a content size of {declared} bytes"
        raise TileFormatError(f"tile {name}: its zstd frame declares {said}, the header raw_len {raw_len}: refused "
                              "before inflating")
    n = len(body)
    while True:  # Last_Block (1 bit), Block_Type (2), Block_Size (21); an RLE block holds one byte
        if at + 3 > n:
            raise TileFormatError(f"tile {name}: the zstd frame ends inside a block")
        bh = body[at] | body[at + 1] << 8 | body[at + 2] << 16
        kind = (bh >> 1) & 3
        if kind == 3:
            raise TileFormatError(f"tile {name}: the zstd frame has a block of the reserved type")
        at += 3 + (1 if kind == 1 else bh >> 3)
        if bh & 1:
            break
    at += 4 * ((body[4] >> 2) & 1)  # the content checksum, when the frame has one
    if at > n:
        raise TileFormatError(f"tile {name}: the zstd frame is truncated ({at} bytes, the body {n})")
    if at < n:
        raise TileFormatError(f"tile {name}: the body has {n - at} bytes after its zstd frame (one frame only)")


def _inflate(body: memoryview, raw_len: int) -> bytes:
    """The body decompressed, never to more than ``raw_len + 1`` bytes: a bounded streaming read, whatever the
    frame declares (python-zstandard's one-shot ``decompress`` allocates the frame's declared content size,
    ``max_output_size`` notwithstanding), with a window no larger than the tile needs."""
    window = 1 << max(20, raw_len.bit_length() + 1)
    with zstandard.ZstdDecompressor(max_window_size=window).stream_reader(bytes(body), read_size=len(body)) as r:
        return r.read(raw_len + 1)


def verify_tile(payload: bytes | memoryview, expect: TileId | None = None) -> TileHeader:
    """Check header and checksum without decompressing; returns the header.

    With ``expect``, also that the payload is that tile: a :class:`TileFormatError` naming both tiles if not.
    """
    h = read_header(payload)
    if expect is not None and h.tile != expect:
        raise TileFormatError(f"payload is for tile {h.tile}, not {expect}")
    return h


def _read_boundaries(payload: bytes | memoryview) -> TileBoundaries:
    h = read_header(payload)
    buf = memoryview(payload)
    try:
        raw = _inflate(buf[HEADER_SIZE : HEADER_SIZE + h.body_len], h.raw_len)
    except zstandard.ZstdError as exc:
        raise TileFormatError(f"tile {h.tile}: compressed body does not decode: {exc}") from None
    if len(raw) != h.raw_len:
        raise TileFormatError(f"tile {h.tile}: body decodes to {len(raw)} bytes, header says {h.raw_len}")
    mv = memoryview(raw)
    n = h.points_per_side
    off = (n * n + 7) // 8
    outdoor = np.unpackbits(np.frombuffer(mv[:off], dtype=np.uint8), count=n * n).astype(bool)
    if int(outdoor.sum()) != h.n_outdoor:
        raise TileFormatError(f"tile {h.tile}: outdoor mask has {int(outdoor.sum())} points, header says {h.n_outdoor}")
    q = h.quantum_m
    ground = np.asarray(np.cumsum(_unzigzag(_unplanes(mv[off:], h.n_outdoor, 4))) * q, dtype=np.float64)  # no copy
    off += 4 * h.n_outdoor
    edges = np.empty((h.n_edges, 6))
    for c in range(6):
        edges[:, c] = np.cumsum(_unzigzag(_unplanes(mv[off:], h.n_edges, 4))) * q
        off += 4 * h.n_edges
    if h.version == 3:
        return _read_v3(h, mv, off, outdoor, ground, edges)
    counts = _unplanes(mv[off:], h.n_outdoor, 2)
    off += 2 * h.n_outdoor
    if h.version == 1:
        lengths = _unplanes(mv[off:], h.n_runs, 2)
        off += 2 * h.n_runs
        ids = _read_run_ids(mv[off:], h)
    else:
        frame = np.array(_FRAME.unpack_from(mv, off), dtype=np.float64)
        off += _FRAME.size
        res = _read_residuals(mv[off:], h.n_runs - h.n_outdoor)
        off += 2 * (h.n_runs - h.n_outdoor)
        ids = _read_run_ids(mv[off:], h)
        lengths = _v2_lengths(h, outdoor, ground, edges, counts, ids, frame, res)
    problem = _decoded_problem(h, counts, lengths, ids)
    if problem is not None:
        raise TileFormatError(f"tile {h.tile}: inconsistent contents: {problem}")
    return _boundaries(h, outdoor, ground, edges, counts, lengths, ids)


def _boundaries(h: TileHeader, outdoor: NDArray[np.bool_], ground: F64, edges: F64, counts: I64, lengths: I64,
                ids: I64) -> TileBoundaries:
    return TileBoundaries(
        tile=h.tile, points_per_side=h.points_per_side, n_az=h.n_az, height_above_ground_m=h.height_above_ground_m,
        outdoor=outdoor, ground_h_m=ground, edges_m=edges, run_counts=counts, run_lengths=lengths,
        run_edges=ids, quantum_m=h.quantum_m,
    )


def _read_v3(h: TileHeader, mv: memoryview, off: int, outdoor: NDArray[np.bool_], ground: F64,
             edges: F64) -> TileBoundaries:
    """Version 3 after the edge table (§9): the frame and the streams, checked, then the envelope decoded."""
    name = f"tile {h.tile}"
    frame = np.array(_FRAME.unpack_from(mv, off), dtype=np.float64)
    off += _FRAME.size
    if not np.all(np.isfinite(frame)) or np.max(np.abs(frame)) > _MAX_FRAME_Q:
        raise TileFormatError(f"{name}: its prediction frame is not finite or out of range")
    n_out = h.n_outdoor
    fixed = _raw_len(h.points_per_side, n_out, h.n_edges, h.n_runs, 3)
    new_counts = _unplanes(mv[off:], n_out, 2)
    off += 2 * n_out
    n_new = int(new_counts.sum())
    if fixed + 2 * n_new > h.raw_len:
        raise TileFormatError(f"{name}: its new-edge counts add up to more than the body holds")
    new_edges = _read_ids(mv[off:], n_new, h.n_edges)
    off += 2 * n_new
    exc_counts = _unplanes(mv[off:], n_out, 2)
    off += 2 * n_out
    n_exc = int(exc_counts.sum())
    if fixed + 2 * n_new + 6 * n_exc != h.raw_len:
        raise TileFormatError(f"{name}: its new-edge and exception counts do not match raw_len")
    exc_bin = _unplanes(mv[off:], n_exc, 2)
    exc_len = _unplanes(mv[off + 2 * n_exc:], n_exc, 2)
    exc_edge = _read_ids(mv[off + 4 * n_exc:], n_exc, h.n_edges) - 1
    if len(new_edges) and new_edges.max() >= h.n_edges:
        raise TileFormatError(f"{name}: inconsistent contents: a new edge is not in the edge table")
    if len(exc_edge) and exc_edge.max() >= h.n_edges:
        raise TileFormatError(f"{name}: inconsistent contents: an exception's edge is not in the edge table")
    if len(exc_len) and (exc_len.min() < 1 or (exc_bin + exc_len).max() > h.n_az):
        raise TileFormatError(f"{name}: inconsistent contents: an exception is empty or reaches past bin n_az")
    if n_exc > 1:  # within a point, in order and apart
        same = np.repeat(np.arange(n_out), exc_counts)
        same = same[1:] == same[:-1]
        if np.any(same & (exc_bin[1:] < exc_bin[:-1] + exc_len[:-1])):
            raise TileFormatError(f"{name}: inconsistent contents: a point's exceptions overlap or are out of order")
    q = h.quantum_m
    idx = np.flatnonzero(outdoor).astype(np.int64)
    px, py = runpredict.frame_positions(frame, idx, h.points_per_side)
    pz = np.rint(ground / q) + h.height_above_ground_q
    st = envelope.EnvelopeStreams(new_counts, new_edges, exc_counts, exc_bin, exc_len, exc_edge)
    got = envelope.decode(np.rint(edges / q), px, py, pz, idx, h.points_per_side, h.n_az, st, h.n_runs)
    if got is None:
        raise TileFormatError(f"{name}: inconsistent contents: its boundaries do not have n_runs = {h.n_runs} runs")
    return _boundaries(h, outdoor, ground, edges, *got)


def _decoded_problem(h: TileHeader, counts: I64, lengths: I64, ids: I64) -> str | None:
    """What :meth:`TileBoundaries.validate` would find wrong with a decoded tile's runs (its message), or None.
    Only what the bytes can get wrong is checked: the arrays' lengths follow from the header, the heights and
    coordinates are integers times the quantum (finite), ``n_az`` was checked with the header, and in version 2 the
    run counts and edges were checked before the prediction (:func:`_v2_lengths`), whose lengths add up to ``n_az`` in each
    point by construction (each point's last run ends at ``n_az``). On Shinjuku's format 2 archive the full
    check was about 7 % of the decode."""
    if h.version == 1 and int(counts.sum()) != h.n_runs:
        return "run_counts must add up to the number of runs"
    if (len(lengths) and lengths.min() < 1) or (len(counts) and counts.min() < 1):
        return "every run is at least one bin and every outdoor point has a run"
    if h.version == 1:
        if h.n_outdoor and not np.all(np.add.reduceat(lengths, _starts(counts)) == h.n_az):
            return f"each outdoor point's runs must add up to n_az = {h.n_az} bins"
        if len(ids) and (ids.min() < OPEN_SKY or ids.max() >= h.n_edges):
            return "run_edges must index edges_m or be -1 (open sky)"
    return None


def _v2_lengths(h: TileHeader, outdoor: NDArray[np.bool_], ground_m: F64, edges_m: F64, counts: I64, ids: I64,
                frame: F64, res: NDArray[np.int32]) -> I64:
    """Version 2: the run lengths from the edge sequences and the residuals, after the checks that keep the
    prediction's indexing inside the arrays (counts, edge ids, a finite frame)."""
    if not np.all(np.isfinite(frame)) or np.max(np.abs(frame)) > _MAX_FRAME_Q:
        raise TileFormatError(f"tile {h.tile}: its prediction frame is not finite or out of range")
    if int(counts.sum()) != h.n_runs or (len(counts) and counts.min() < 1):  # (also with no outdoor point)
        raise TileFormatError(f"tile {h.tile}: inconsistent contents: run counts do not add up to n_runs")
    if len(ids) and (ids.min() < OPEN_SKY or ids.max() >= h.n_edges):
        raise TileFormatError(f"tile {h.tile}: inconsistent contents: run edges must index the edge table")
    if len(res) and (res.max() > h.n_az // 2 or res.min() < -((h.n_az - 1) // 2)):
        raise TileFormatError(f"tile {h.tile}: a run-end residual lies outside (-n_az/2, n_az/2]")
    q = h.quantum_m
    px, py = runpredict.frame_positions(frame, np.flatnonzero(outdoor).astype(np.int64), h.points_per_side)
    pz = np.rint(ground_m / q) + h.height_above_ground_q
    return runpredict.lengths_from_residuals(np.rint(edges_m / q), px, py, pz, counts, res, ids, h.n_az)


@dataclass(frozen=True, eq=False)
class DecodedTile:
    """A decoded tile: the stored geometry and the boundaries it implies.

    ``el_deg`` (n_outdoor, n_az) float32 boundary elevation [deg] in [0, 90); ``dist_m`` (n_outdoor,
    n_az) float32 horizontal distance to the boundary's edge [m] (+inf for open sky); ``point_index``
    (n_outdoor,) row-major grid index; ``east_m``, ``north_m`` (n_outdoor,) positions in the tile frame;
    ``ground_h_m`` (n_outdoor,) ground height [m]; ``lon_deg``, ``lat_deg`` (n_outdoor,).
    """

    boundaries: TileBoundaries
    point_index: I64
    east_m: F64
    north_m: F64
    lon_deg: F64
    lat_deg: F64

    @property
    def tile(self) -> TileId:
        return self.boundaries.tile

    def expanded_bytes(self) -> int:
        """What the tile holds beyond its compact arrays [bytes]: the planes it has expanded so far (``el_deg``,
        ``dist_m``, the distances' per-run pair) and the matcher's skies attached to it (``_skies``,
        :func:`shadowmatch.core.match.visibility.tile_sky`)."""
        d = self.__dict__
        n = sum(int(d[k].nbytes) for k in ("el_deg", "dist_m", "_dist_pair") if k in d)
        for sky in list(d.get("_skies", {}).values()):
            n += int(sky.full_t.nbytes) + int(sky.reduced_t.nbytes)
        return n

    @property
    def n_az(self) -> int:
        return self.boundaries.n_az

    @property
    def ground_h_m(self) -> F64:
        return self.boundaries.ground_h_m

    @cached_property
    def _el_pair(self) -> NDArray[np.complex64]:
        """Per run ``α + iβ`` (tan el = α sin θ + β cos θ): computed on the first use of the numpy path."""
        tb = self.boundaries
        pz = tb.ground_h_m + tb.height_above_ground_m
        alpha, beta = run_el_coefficients(np.repeat(self.east_m, tb.run_counts), np.repeat(self.north_m, tb.run_counts),
                                          np.repeat(pz, tb.run_counts), tb.edges_m, tb.run_edges)
        return _pair(alpha, beta)

    @cached_property
    def _dist_pair(self) -> NDArray[np.complex64]:
        """Per run ``γ + iδ`` (1 / d = γ sin θ + δ cos θ): computed on the first use of the distances."""
        tb = self.boundaries
        gamma, delta = run_dist_coefficients(np.repeat(self.east_m, tb.run_counts), np.repeat(self.north_m, tb.run_counts),
                                             tb.edges_m, tb.run_edges)
        return _pair(gamma, delta)

    def _expand(self, pair: NDArray[np.complex64]) -> NDArray[np.float32]:
        """``a·sin θ + b·cos θ`` per (outdoor point, bin) from per-run pairs ``a + ib``.

        One complex64 repeat and one complex multiply by ``sin θ − i·cos θ``: the real part is the
        wanted value (numpy repeats 8-byte items and multiplies complex64 several times faster than it
        does the same work on two float32 arrays). Returns a (n_outdoor, n_az) view.
        """
        tb = self.boundaries
        z = np.repeat(pair, tb.run_lengths).reshape(len(self.point_index), tb.n_az)
        z *= _bin_rotor(tb.n_az)
        return z.real

    @cached_property
    def el_deg(self) -> NDArray[np.float32]:
        return self.el_deg_raised(0.0)

    def el_deg_raised(self, raise_m: float) -> NDArray[np.float32]:
        """The boundary [deg] (n_outdoor, n_az) seen from ``raise_m`` [m] above the grid points, from the
        same winning edges: ``tan el' = tan el − raise/d`` (exact for each stored edge; see
        :func:`shadowmatch.core.match.visibility.raised_boundary` for what this cannot see). A new array each call
        (``el_deg`` caches the unraised one): matching's sky keeps its own azimuth-major copy, so the tile
        need not keep this one too."""
        tb = self.boundaries
        sin_c, cos_c = _bin_sincos(tb.n_az)
        fast = fastdecode.el_deg(self.east_m, self.north_m, tb.ground_h_m + tb.height_above_ground_m, tb.edges_m,
                                 tb.run_counts, tb.run_lengths, tb.run_edges, sin_c, cos_c, raise_m)
        if fast is not None:  # compiled (numba installed): the same values, within 2e-5° (core/tiles/fastdecode.py)
            return fast
        if raise_m == 0.0:
            t = np.maximum(self._expand(self._el_pair), np.float32(0.0))
            return atan_deg_inplace(t)  # within ATAN_MAX_ERROR_DEG of the exact arctangent, 3.4x numpy's
        t = np.array(self._expand(self._el_pair), dtype=np.float32)
        inv = self._expand(self._dist_pair)  # the per-run distance pair is kept (compact); no distance plane
        t -= np.float32(raise_m) * np.maximum(inv, np.float32(0.0))
        np.maximum(t, np.float32(0.0), out=t)
        return atan_deg_inplace(t)

    @cached_property
    def dist_m(self) -> NDArray[np.float32]:
        tb = self.boundaries
        sin_c, cos_c = _bin_sincos(tb.n_az)
        fast = fastdecode.dist_m(self.east_m, self.north_m, tb.edges_m, tb.run_counts, tb.run_lengths, tb.run_edges,
                                 sin_c, cos_c)
        if fast is not None:  # compiled (numba installed): the same distances, formed in float64
            return fast
        inv = np.ascontiguousarray(self._expand(self._dist_pair))
        with np.errstate(divide="ignore"):
            d = np.float32(1.0) / inv
        d[~(inv > 0)] = np.inf
        return d


@functools.lru_cache(maxsize=8)
def _bin_sincos(n_az: int) -> tuple[F64, F64]:
    """sin θ and cos θ [float64] at the bin centres (read-only)."""
    th = np.radians(bin_centers_deg(n_az))
    s, c = np.sin(th), np.cos(th)
    s.flags.writeable = False
    c.flags.writeable = False
    return s, c


@functools.lru_cache(maxsize=8)
def _bin_rotor(n_az: int) -> NDArray[np.complex64]:
    """``sin θ − i·cos θ`` at the bin centres (read-only)."""
    th = np.radians(bin_centers_deg(n_az))
    w = (np.sin(th) - 1j * np.cos(th)).astype(np.complex64)
    w.flags.writeable = False
    return w


def _pair(re: F64, im: F64) -> NDArray[np.complex64]:
    out = np.empty(len(re), dtype=np.complex64)
    out.real, out.imag = re, im
    return out


def decode_tile(payload: bytes | memoryview, *, scheme: TileScheme | None = None) -> DecodedTile:
    """Decode a payload; elevations and distances are evaluated lazily on first access.

    Raises :class:`TruncatedTileError`, :class:`BadMagicError`, :class:`UnsupportedVersionError`,
    :class:`ChecksumError` or :class:`TileFormatError`; never returns partial data.
    """
    tb = _read_boundaries(payload)
    if scheme is None or scheme.zoom != tb.tile.z or scheme.points_per_side != tb.points_per_side:
        scheme = TileScheme(tb.tile.z, tb.points_per_side)
    lon, lat, east, north = scheme.point_positions(tb.tile)
    idx = tb.point_index()
    return DecodedTile(tb, idx, east[idx], north[idx], lon[idx], lat[idx])
