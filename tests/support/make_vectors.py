"""Shared test vectors of the tile format (docs/tile-format.md, docs/decoders.md): written by the Python codec,
checked by every decoder (pytest: tests/core/test_vectors.py; node: js/tileformat/test/vectors.test.js).

    python -m tests.support.make_vectors            # (re)write tests/vectors/ and js/tileformat/test/vectors/
    python -m tests.support.make_vectors --check    # exit 1 if tests/vectors/ differs from what this makes now

The JavaScript package keeps its own copy (``js/tileformat/test/vectors/``, so that its tests run from the
package alone); ``tests/core/test_js_package.py`` checks that the copy equals ``tests/vectors/``.

``tests/vectors/manifest.json`` lists:

* **golden** payloads (``NAME.smsk``) with their decoded contents in ``NAME.json``: the header, the stored
  arrays (outdoor mask, ground heights, edge table, runs) and the evaluated arrays (``el_deg``, ``dist_m``
  with ``null`` for +∞, one row per outdoor point, and the points' ``lon_deg``/``lat_deg``/``east_m``/``north_m``);
* **corrupt** payloads with the error ``kind`` a decoder must raise: ``truncated``, ``bad_magic``,
  ``unsupported_version``, ``checksum`` or ``format`` (any other inconsistency).

Deterministic: fixed geometry, fixed zstd level. The corrupt payloads are made from the golden payload's
bytes, so they stay consistent with it. Floats are written as the shortest decimal that reads back to the
same float32 (evaluated arrays) or float64 (inputs); decoders compare evaluated values within
``manifest["tolerance"]`` (float32 evaluation differs in the last bits between implementations).
"""

from __future__ import annotations

import argparse
import json
import math
import struct
import sys
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import zstandard

from shadowmatch.core.tiles.edges import OPEN_SKY, brute_force_bin_edges
from shadowmatch.core.tiles.tileformat import (
    _HEADER,
    HEADER_SIZE,
    TileBoundaries,
    decode_tile,
    encode_tile,
    read_header,
)
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = ["VECTORS_DIR", "corrupt_payloads", "expected_contents", "golden_tiles", "main", "make_vectors"]

VECTORS_DIR = Path(__file__).resolve().parents[1] / "vectors"
JS_VECTORS_DIR = Path(__file__).resolve().parents[2] / "js" / "tileformat" / "test" / "vectors"
"""The JavaScript package's copy of the vectors (written with the default ``--out``)."""
ZSTD_LEVEL = 19
TOLERANCE = {"el_deg_abs": 1e-4, "dist_m_rel": 1e-5, "position_m_abs": 1e-6, "lonlat_deg_abs": 1e-9}
"""What a decoder must meet against the golden ``el_deg``/``dist_m``/positions (and exactly equal integers)."""


def _street() -> TileBoundaries:
    """A 6 × 6 tile of a street canyon running north-south (24 bins): two rows of flat-roofed blocks of
    different heights, a sloped edge across the north end, points inside the blocks indoors, ground
    heights from −1.2 to 3.4 m. Boundaries from the reference kernel."""
    tile = TileId(19, 428425, 228811)  # Tsim Sha Tsui, 22.3° N
    n_side, n_az = 6, 24
    scheme = TileScheme(tile.z, n_side)
    e, n = scheme.point_enu(tile)
    edges = []
    heights = [18.0, 42.5, 27.25, 60.0, 33.0, 12.5]
    for side, x0 in enumerate((-9.0, 9.0)):
        for k in range(3):
            h = heights[3 * side + k]
            y0, y1 = -30.0 + 20.0 * k, -12.0 + 20.0 * k
            edges.append([x0, y0, h, x0, y1, h])
            edges.append([x0, y1, h, x0 + (-15.0 if x0 < 0 else 15.0), y1, h])
    edges.append([-25.0, 38.0, 20.0, 25.0, 41.0, 31.5])  # sloped, across the north end
    edges_m = np.array(edges)
    outdoor = np.abs(e) < 9.0
    outdoor[[0, 35]] = False  # two corner points indoors whatever the spacing
    idx = np.flatnonzero(outdoor)
    ground = np.linspace(-1.2, 3.4, len(idx)).round(3)
    bin_edge, _, _ = brute_force_bin_edges(e[idx], n[idx], ground + 1.5, edges_m, n_az)
    return TileBoundaries.from_bin_edges(tile, n_side, 1.5, outdoor, ground, edges_m, bin_edge)


def _handmade() -> TileBoundaries:
    """Runs assigned by hand on a 2 × 2 tile at 60° N, zoom 16 (8 bins, quantum 0.5 mm, points 2 m above
    the ground), to reach the evaluation's corners: an edge seen from below the point (elevation clamped to
    0), a vertical edge (no horizontal extent: zero coefficients, 0° and +∞), an edge behind the ray (1/d ≤ 0: +∞), a sloped edge,
    open sky, and one point with a single run."""
    tile = TileId(16, 40960, 18924)
    scheme = TileScheme(tile.z, 2)
    e, n = scheme.point_enu(tile)
    edges_m = np.array([
        [e[0] - 5.0, n[0] + 8.0, 30.0, e[0] + 5.0, n[0] + 8.0, 30.0],    # 0: north of point 0, high
        [e[0] - 5.0, n[0] - 8.0, -4.0, e[0] + 5.0, n[0] - 8.0, -4.0],    # 1: below point 0's eye
        [e[1] + 4.0, n[1] + 4.0, 0.0, e[1] + 4.0, n[1] + 4.0, 20.0],    # 2: vertical: a × e = 0
        [e[1] + 3.0, n[1] - 6.0, 9.0, e[1] + 10.0, n[1] + 6.0, 21.0],    # 3: sloped, east of point 1
    ])
    outdoor = np.array([True, True, False, True])
    ground = np.array([0.25, -0.75, 4.5])
    run_counts = np.array([4, 3, 1])
    run_lengths = np.array([2, 2, 1, 3, 1, 3, 4, 8])
    run_edges = np.array([0, OPEN_SKY, 1, 0, 2, 3, OPEN_SKY, OPEN_SKY])
    return TileBoundaries(tile=tile, points_per_side=2, n_az=8, height_above_ground_m=2.0, outdoor=outdoor,
                          ground_h_m=ground, edges_m=edges_m, run_counts=run_counts, run_lengths=run_lengths,
                          run_edges=run_edges, quantum_m=0.0005)


def _open_sky() -> TileBoundaries:
    """3 × 3 points, all outdoor, no edge at all (an empty edge table), 4 bins, southern hemisphere."""
    tile = TileId(18, 123456, 150000)
    nn = 9
    return TileBoundaries(tile=tile, points_per_side=3, n_az=4, height_above_ground_m=1.5,
                          outdoor=np.ones(nn, dtype=bool), ground_h_m=np.arange(nn) * 0.125,
                          edges_m=np.zeros((0, 6)), run_counts=np.ones(nn, dtype=np.int64),
                          run_lengths=np.full(nn, 4, dtype=np.int64), run_edges=np.full(nn, OPEN_SKY))


def _all_indoor() -> TileBoundaries:
    """4 × 4 points, none outdoor: a tile of zero boundaries (empty sections)."""
    tile = TileId(19, 428426, 228811)
    z = np.zeros(0, dtype=np.int64)
    return TileBoundaries(tile=tile, points_per_side=4, n_az=36, height_above_ground_m=1.5,
                          outdoor=np.zeros(16, dtype=bool), ground_h_m=np.zeros(0), edges_m=np.zeros((0, 6)),
                          run_counts=z, run_lengths=z, run_edges=z)


def _ring() -> TileBoundaries:
    """One outdoor point of a 2 × 2 tile inside a 257-sided courtyard of radius 60 m (360 bins; vertices on an
    eighth-metre grid), the roof line a sawtooth of whole metres from 12 to 40 m: every side wins a bin, so the
    tile has more edges than one byte numbers (format 2 then stores the run edges as whole 2-byte values, not
    byte planes). Boundaries from the reference kernel."""
    tile = TileId(19, 428425, 228812)
    n_side, n_az, k = 2, 360, 257
    e, n = TileScheme(tile.z, n_side).point_enu(tile)
    a = np.linspace(0.0, 2.0 * np.pi, k + 1)
    x = np.round((e[0] + 60.0 * np.sin(a)) * 8.0) / 8.0
    y = np.round((n[0] + 60.0 * np.cos(a)) * 8.0) / 8.0
    h = 12.0 + ((np.arange(k + 1) * 7) % 29)
    x[-1], y[-1], h[-1] = x[0], y[0], h[0]
    edges_m = np.stack([x[:-1], y[:-1], h[:-1], x[1:], y[1:], h[1:]], axis=1)
    outdoor = np.array([True, False, False, False])
    ground = np.array([0.5])
    bin_edge, _, _ = brute_force_bin_edges(e[:1], n[:1], ground + 1.5, edges_m, n_az)
    return TileBoundaries.from_bin_edges(tile, n_side, 1.5, outdoor, ground, edges_m, bin_edge)


_GOLDEN = {"street": _street, "handmade": _handmade, "open_sky": _open_sky, "all_indoor": _all_indoor,
           "street_v2": _street, "handmade_v2": _handmade, "ring_v2": _ring,
           "street_v3": _street, "handmade_v3": _handmade, "ring_v3": _ring}
"""The golden tiles; a name ending in ``_v2`` is the same tile in format version 2 (run ends predicted), in ``_v3``
in format version 3 (boundaries predicted from the point north)."""


def golden_version(name: str) -> int:
    """The format version of golden tile ``name``."""
    return 3 if name.endswith("_v3") else 2 if name.endswith("_v2") else 1


def golden_tiles() -> dict[str, TileBoundaries]:
    """The golden tiles by name (each function's docstring says what it exercises)."""
    return {name: make() for name, make in _GOLDEN.items()}


def encode_golden(name: str, tb: TileBoundaries) -> bytes:
    """Golden tile ``name`` encoded as the vectors hold it."""
    return encode_tile(tb, level=ZSTD_LEVEL, version=golden_version(name))


def _f32(a: Any) -> list[Any]:
    """float32 values as the shortest decimals that read back to them; +inf as None."""
    out: list[Any] = []
    for v in np.asarray(a, dtype=np.float32).ravel():
        out.append(None if math.isinf(v) else float(np.format_float_positional(v, unique=True, trim="0")))
    return out


def _f64(a: Any) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=np.float64).ravel()]


def _rows(flat: list[Any], width: int) -> list[list[Any]]:
    return [flat[i:i + width] for i in range(0, len(flat), width)]


def expected_contents(payload: bytes) -> dict[str, Any]:
    """What the Python decoder reads from ``payload``, in the vectors' JSON form."""
    h = read_header(payload)
    d = decode_tile(payload)
    tb = d.boundaries
    n_az = tb.n_az
    return {
        "header": {
            "version": h.version, "flags": h.flags, "z": h.tile.z, "x": h.tile.x, "y": h.tile.y,
            "points_per_side": h.points_per_side, "n_az": h.n_az, "quantum_um": h.quantum_um,
            "height_above_ground_q": h.height_above_ground_q, "n_outdoor": h.n_outdoor, "n_edges": h.n_edges,
            "n_runs": h.n_runs, "body_len": h.body_len, "raw_len": h.raw_len,
        },
        "outdoor": "".join("1" if v else "0" for v in tb.outdoor),
        "point_index": [int(v) for v in d.point_index],
        "ground_h_m": _f64(tb.ground_h_m),
        "edges_m": _rows(_f64(tb.edges_m), 6),
        "run_counts": [int(v) for v in tb.run_counts],
        "run_lengths": [int(v) for v in tb.run_lengths],
        "run_edges": [int(v) for v in tb.run_edges],
        "lon_deg": _f64(d.lon_deg),
        "lat_deg": _f64(d.lat_deg),
        "east_m": _f64(d.east_m),
        "north_m": _f64(d.north_m),
        "el_deg": _rows(_f32(d.el_deg), n_az),
        "dist_m": _rows(_f32(d.dist_m), n_az),
    }


def _with_crc(blob: bytes) -> bytes:
    """``blob`` (header ‖ body ‖ old crc) with its checksum recomputed."""
    body = blob[:-4]
    return body + struct.pack("<I", zlib.crc32(body))


def _patch(payload: bytes, offset: int, fmt: str, value: int, *, fix_crc: bool) -> bytes:
    b = bytearray(payload)
    struct.pack_into(fmt, b, offset, value)
    return _with_crc(bytes(b)) if fix_crc else bytes(b)


def _reencode_raw(payload: bytes, raw: bytes) -> bytes:
    """``payload`` with its body replaced by ``raw`` (compressed; body_len, raw_len and crc updated)."""
    body = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True).compress(raw)
    head = bytearray(payload[:HEADER_SIZE])
    struct.pack_into("<II", head, 44, len(body), len(raw))
    return _with_crc(bytes(head) + body + b"\0\0\0\0")


def _v2_corrupt(golden_v2: bytes) -> list[tuple[str, str, str, bytes]]:
    """Format 2's own inconsistencies, made from the golden ``street_v2`` payload's bytes."""
    h = read_header(golden_v2)
    raw = zstandard.ZstdDecompressor().decompress(golden_v2[HEADER_SIZE:-4])
    n = h.points_per_side
    off_frame = (n * n + 7) // 8 + 4 * h.n_outdoor + 24 * h.n_edges + 2 * h.n_outdoor
    off_res = off_frame + 48
    n_res = h.n_runs - h.n_outdoor
    nan_frame = bytearray(raw)
    struct.pack_into("<d", nan_frame, off_frame + 8, math.nan)
    far_res = bytearray(raw)
    zz = 2 * (h.n_az // 2 + 1)  # the zigzag code of n_az/2 + 1: one past the largest residual
    far_res[off_res], far_res[off_res + n_res] = zz & 0xFF, zz >> 8
    long_run = bytearray(raw)  # the first point's first residual + 1 … until its second run has no bin left
    first = raw[off_res] | raw[off_res + n_res] << 8
    res0 = (first >> 1) ^ -(first & 1)
    tb = decode_tile(golden_v2).boundaries
    grow = int(tb.run_lengths[1])  # the first run's end moved onto the second run's end: a run of 0 bins
    code = ((res0 + grow) << 1) ^ ((res0 + grow) >> 63)
    long_run[off_res], long_run[off_res + n_res] = code & 0xFF, code >> 8
    return [
        ("v2_frame_nan", "format", "format 2: a NaN in the prediction frame", _reencode_raw(golden_v2, bytes(nan_frame))),
        ("v2_residual_out_of_range", "format", "format 2: a run-end residual of n_az/2 + 1",
         _reencode_raw(golden_v2, bytes(far_res))),
        ("v2_run_of_no_bin", "format", "format 2: a residual that leaves the next run no bin",
         _reencode_raw(golden_v2, bytes(long_run))),
        ("v2_runs_fewer_than_points", "format", "format 2: n_runs < n_outdoor (raw_len recomputed to match)",
         _v2_fewer_runs(golden_v2, h)),
    ]


def _v2_fewer_runs(golden_v2: bytes, h: Any) -> bytes:
    """The header's n_runs set below n_outdoor, raw_len set to what the formula would give: refused."""
    b = bytearray(golden_v2)
    struct.pack_into("<I", b, 40, h.n_outdoor - 1)
    return _with_crc(bytes(b))


def small_tile(version: int, n_out: int, n_runs: int, raw: bytes) -> bytes:
    """A payload of a 2 × 2 grid with no edge (tile 18/1/1, 36 bins) around the decompressed body ``raw``: its header
    consistent with the counts given, its checksum valid, whatever the body holds."""
    body = zstandard.ZstdCompressor(level=ZSTD_LEVEL, write_content_size=True).compress(raw)
    head = _HEADER.pack(b"SMSK", version, 0, 18, 1, 1, 2, 36, 1000, 1500, n_out, 0, n_runs, len(body), len(raw))
    return _with_crc(head + body + b"\0\0\0\0")


V2_FRAME = struct.pack("<6d", 0.0, 0.0, 1000.0, 0.0, 0.0, -1000.0)
"""A prediction frame for :func:`small_tile` bodies of format 2."""


def _no_run_payloads() -> list[tuple[str, str, str, bytes]]:
    """Two small tiles whose header is consistent but whose runs are not (:func:`small_tile`)."""
    no_run = small_tile(1, 1, 0, b"\x80" + b"\0" * 4 + b"\0\0")  # one outdoor point, its run count 0, no run at all
    no_point = small_tile(2, 0, 1, b"\0" + V2_FRAME + b"\0\0" + b"\0\0")  # no outdoor point, one run (one residual)
    return [
        ("point_without_run", "format", "an outdoor point with a run count of 0, and no run in the tile", no_run),
        ("v2_runs_without_points", "format", "format 2: one run and no outdoor point", no_point),
    ]


def _v3_sections(payload: bytes) -> tuple[Any, bytes, dict[str, Any]]:
    """A version 3 payload's header, the raw body before its frame, and its streams as arrays."""
    h = read_header(payload)
    raw = zstandard.ZstdDecompressor().decompress(payload[HEADER_SIZE:-4])
    n = h.points_per_side
    off = (n * n + 7) // 8 + 4 * h.n_outdoor + 24 * h.n_edges
    head, frame = raw[:off], raw[off:off + 48]
    off += 48

    def take(count: int) -> Any:
        nonlocal off
        v = np.frombuffer(raw, np.uint8, 2 * count, off).reshape(2, count)
        off += 2 * count
        return (v[0].astype(np.int64) | v[1].astype(np.int64) << 8)

    st: dict[str, Any] = {"frame": frame}
    st["new_counts"] = take(h.n_outdoor)
    st["new_edges"] = take(int(st["new_counts"].sum()))  # (planes: these tiles have fewer than 256 edges)
    st["exc_counts"] = take(h.n_outdoor)
    n_exc = int(st["exc_counts"].sum())
    for k in ("exc_bin", "exc_len", "exc_edge"):
        st[k] = take(n_exc)
    return h, head, st


def _v3_payload(golden_v3: bytes, change: Any) -> bytes:
    """``golden_v3`` with its streams changed by ``change(streams)`` and the body re-encoded around them."""
    h, head, st = _v3_sections(golden_v3)
    change(st)
    planes = b"".join(np.stack([np.asarray(st[k], np.int64) & 0xFF, np.asarray(st[k], np.int64) >> 8]).astype(
        np.uint8).tobytes() for k in ("new_counts", "new_edges", "exc_counts", "exc_bin", "exc_len", "exc_edge"))
    return _reencode_raw(golden_v3, head + st["frame"] + planes)


def _v3_corrupt(golden_v3: bytes) -> list[tuple[str, str, str, bytes]]:
    """Format 3's own inconsistencies, made from the golden ``street_v3`` payload's bytes."""
    h, _, _ = _v3_sections(golden_v3)

    def nan_frame(st: dict[str, Any]) -> None:
        st["frame"] = struct.pack("<6d", 0.0, math.nan, 1000.0, 0.0, 0.0, -1000.0)

    def new_beyond(st: dict[str, Any]) -> None:
        st["new_edges"][0] = h.n_edges

    def exceptions(bins: list[int], lens: list[int]) -> Any:
        def change(st: dict[str, Any]) -> None:  # the first point's exceptions replaced by these, on open sky
            first = int(st["exc_counts"][0])
            st["exc_counts"][0] = len(bins)
            for k, v in (("exc_bin", bins), ("exc_len", lens), ("exc_edge", [0] * len(bins))):
                st[k] = np.r_[np.asarray(v, np.int64), st[k][first:]]
        return change

    def more_new(st: dict[str, Any]) -> None:
        st["new_counts"][0] += 1000  # (the body is not re-padded: the counts promise more than it holds)

    no_fit = _v3_payload(golden_v3, more_new)
    return [
        ("v3_frame_nan", "format", "format 3: a NaN in the prediction frame", _v3_payload(golden_v3, nan_frame)),
        ("v3_new_edge_beyond_table", "format", "format 3: a new edge id beyond the edge table",
         _v3_payload(golden_v3, new_beyond)),
        ("v3_exception_past_n_az", "format", "format 3: an exception that reaches past bin n_az",
         _v3_payload(golden_v3, exceptions([h.n_az - 2], [3]))),
        ("v3_exception_of_no_bin", "format", "format 3: an exception of no bin",
         _v3_payload(golden_v3, exceptions([3], [0]))),
        ("v3_exceptions_overlap", "format", "format 3: two exceptions of one point that overlap",
         _v3_payload(golden_v3, exceptions([2, 4], [3, 2]))),
        ("v3_counts_past_body", "format", "format 3: new-edge counts that promise more ids than the body holds",
         no_fit),
        ("v3_runs_not_n_runs", "format", "format 3: the header's n_runs one more than the boundaries have",
         _patch(golden_v3, 40, "<I", h.n_runs + 1, fix_crc=True)),
    ]


def corrupt_payloads(golden: bytes, golden_v2: bytes | None = None,
                     golden_v3: bytes | None = None) -> list[tuple[str, str, str, bytes]]:
    """(name, error kind, what is wrong, payload) made from the golden ``street`` payload's bytes (and format 2's
    from ``street_v2``'s, format 3's from ``street_v3``'s)."""
    h = read_header(golden)
    raw = zstandard.ZstdDecompressor().decompress(golden[HEADER_SIZE:-4])
    n = h.points_per_side
    # the run lengths section: after mask, ground, edges and run counts
    off_lengths = (n * n + 7) // 8 + 4 * h.n_outdoor + 24 * h.n_edges + 2 * h.n_outdoor
    bad_len = bytearray(raw)
    bad_len[off_lengths] += 1  # the first point's first run one bin longer: its runs no longer sum to n_az
    off_ids = off_lengths + 2 * h.n_runs
    bad_id = bytearray(raw)
    bad_id[off_ids + h.n_runs] = 0xFF  # high byte of the first run's edge id: beyond the table
    bad_mask = bytearray(raw)
    bad_mask[0] ^= 0x80 if not raw[0] & 0x80 else 0x40  # one more outdoor point than the header says
    flipped_body = bytearray(golden)
    flipped_body[HEADER_SIZE + 5] ^= 0x01
    flipped_crc = bytearray(golden)
    flipped_crc[-1] ^= 0x10
    garbage_body = bytearray(golden)
    for i in range(HEADER_SIZE, len(golden) - 4):
        garbage_body[i] = (i * 37 + 11) & 0xFF
    return [
        ("truncated_5_bytes", "truncated", "5 bytes: shorter than magic + version", golden[:5]),
        ("truncated_header", "truncated", "40 bytes: the header cut short", golden[:40]),
        ("truncated_body", "truncated", "the last 10 bytes missing", golden[:-10]),
        ("empty", "truncated", "no bytes at all", b""),
        ("bad_magic", "bad_magic", "magic 'XMSK'", b"X" + golden[1:]),
        ("gzip_magic", "bad_magic", "a gzip stream, not a tile", bytes.fromhex("1f8b0800000000000003") + golden[10:40]),
        ("version_4", "unsupported_version", "version 4 (checksum left stale: version comes first)",
         _patch(golden, 4, "<H", 4, fix_crc=False)),
        ("flags_1", "unsupported_version", "flags 1, checksum recomputed", _patch(golden, 6, "<H", 1, fix_crc=True)),
        ("body_bit_flip", "checksum", "one bit of the body flipped", bytes(flipped_body)),
        ("crc_bit_flip", "checksum", "one bit of the stored checksum flipped", bytes(flipped_crc)),
        ("trailing_byte", "format", "one byte after the checksum", golden + b"\0"),
        ("x_out_of_range", "format", "x ≥ 2^z, checksum recomputed", _patch(golden, 12, "<I", 1 << 19, fix_crc=True)),
        ("counts_inconsistent", "format", "n_outdoor + 1 (raw_len no longer matches), checksum recomputed",
         _patch(golden, 32, "<I", h.n_outdoor + 1, fix_crc=True)),
        ("too_many_bins", "format", "n_outdoor 4,097 × n_az 65,535: more than the 2^28 bins a tile may hold, checksum "
         "recomputed", _patch(_patch(golden, 32, "<I", 4097, fix_crc=False), 22, "<H", 65535, fix_crc=True)),
        ("zstd_garbage", "format", "a body that is not zstd, checksum recomputed", _with_crc(bytes(garbage_body))),
        ("runs_not_n_az", "format", "a point's runs add up to n_az + 1 bins", _reencode_raw(golden, bytes(bad_len))),
        ("edge_beyond_table", "format", "a run's edge id beyond the edge table", _reencode_raw(golden, bytes(bad_id))),
        ("mask_population", "format", "outdoor mask with one point more than n_outdoor",
         _reencode_raw(golden, bytes(bad_mask))),
    ] + _no_run_payloads() + (_v2_corrupt(golden_v2) if golden_v2 is not None else []) + (
        _v3_corrupt(golden_v3) if golden_v3 is not None else [])


def _json_text(obj: dict[str, Any]) -> str:
    """One key per line, arrays compact (2-D arrays one row per line): small and diff-friendly."""
    lines = []
    for k, v in obj.items():
        if isinstance(v, list) and v and isinstance(v[0], list):
            inner = ",\n  ".join(json.dumps(r, separators=(",", ":")) for r in v)
            lines.append(f' {json.dumps(k)}: [\n  {inner}\n ]')
        else:
            lines.append(f" {json.dumps(k)}: {json.dumps(v, separators=(',', ':'), ensure_ascii=False)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def make_vectors(golden_payloads: dict[str, bytes] | None = None) -> dict[str, bytes]:
    """File name → contents of the whole vectors folder.

    ``golden_payloads`` (name → bytes) replaces the freshly encoded golden payloads (the up-to-date test
    passes the committed ones, so that a zstd release that compresses differently does not count as a change).
    """
    files: dict[str, bytes] = {}
    manifest: dict[str, Any] = {
        "format_version": 1,
        "format_versions": [1, 2, 3],
        "generator": "python -m tests.support.make_vectors",
        "tolerance": TOLERANCE,
        "golden": [],
        "corrupt": [],
    }
    for name, tb in golden_tiles().items():
        payload = (golden_payloads or {}).get(name) or encode_golden(name, tb)
        files[f"{name}.smsk"] = payload
        files[f"{name}.json"] = _json_text(expected_contents(payload)).encode()
        manifest["golden"].append({"name": name, "payload": f"{name}.smsk", "expected": f"{name}.json",
                                   "about": " ".join((_GOLDEN[name].__doc__ or "").split())})
    for name, kind, about, payload in corrupt_payloads(files["street.smsk"], files["street_v2.smsk"],
                                                       files["street_v3.smsk"]):
        files[f"corrupt_{name}.smsk"] = payload
        manifest["corrupt"].append({"name": name, "payload": f"corrupt_{name}.smsk", "error": kind, "about": about})
    files["manifest.json"] = (json.dumps(manifest, indent=1, ensure_ascii=False) + "\n").encode()
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=VECTORS_DIR, help="folder to write (default tests/vectors)")
    ap.add_argument("--check", action="store_true", help="compare with the folder instead of writing it")
    args = ap.parse_args(argv)
    files = make_vectors()
    if args.check:
        existing = {p.name for p in args.out.glob("*")} if args.out.is_dir() else set()
        bad = sorted(n for n, data in files.items() if not (args.out / n).is_file() or (args.out / n).read_bytes() != data)
        bad += sorted(existing - set(files))
        for n in bad:
            print(f"differs: {args.out / n}", file=sys.stderr)
        return 1 if bad else 0
    outs = [args.out, JS_VECTORS_DIR] if args.out == VECTORS_DIR else [args.out]
    for out in outs:
        out.mkdir(parents=True, exist_ok=True)
        for old in out.glob("*"):
            if old.name not in files:
                old.unlink()
        for n, data in files.items():
            (out / n).write_bytes(data)
        print(f"wrote {len(files)} files ({sum(map(len, files.values())):,} bytes) to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
