"""Tile format version 3: each boundary predicted from the point north of it, with the new edges and the
exceptions stored (core/tiles/envelope.py, docs/tile-format.md §9). Every decoder must recover the exact runs."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import zstandard
from hypothesis import given, settings

from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles import envelope, runpredict
from shadowmatch.core.tiles.tileformat import (
    _HEADER,
    HEADER_SIZE,
    SECTION_NAMES,
    TileBoundaries,
    _read_boundaries,
    decode_tile,
    encode_tile,
    read_header,
    section_sizes,
)
from tests.support.tooling import js_read_boundaries

from .test_format2 import _fine_bins_tile, _tile_with_edges, _tiles
from .test_tileformat import random_tiles
from .tilesamples import canyon_tile


def _streams(tb: TileBoundaries) -> tuple[envelope.EnvelopeStreams, tuple[object, ...]]:
    """The streams of ``tb`` (its edges numbered as a payload numbers them) and the coder's inputs."""
    d = _read_boundaries(encode_tile(tb, level=1, version=2))
    eq, px, py, pz = runpredict.tile_inputs(d)
    args = (eq, px, py, pz, d.point_index(), d.points_per_side, d.n_az)
    return envelope.encode(*args, d.run_counts, d.run_lengths, d.run_edges), (*args, d)


@pytest.mark.parametrize("decoder", ["default", "numpy"])
def test_format_3_decodes_the_same_boundaries_as_format_1(decoder: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if decoder == "numpy":
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    for tb in _tiles():
        p1, p3 = encode_tile(tb, level=3), encode_tile(tb, level=3, version=3)
        assert read_header(p3).version == 3
        d1, d3 = decode_tile(p1), decode_tile(p3)
        for k in ("run_counts", "run_lengths", "run_edges"):
            np.testing.assert_array_equal(getattr(d3.boundaries, k), getattr(d1.boundaries, k), err_msg=k)
        np.testing.assert_array_equal(d3.boundaries.edges_m, d1.boundaries.edges_m)
        np.testing.assert_array_equal(d3.el_deg, d1.el_deg)  # (evaluated from the same runs)
        np.testing.assert_array_equal(d3.dist_m, d1.dist_m)


def test_the_envelope_predicts_most_bins_and_saves_bytes() -> None:
    """On street canyons (exact runs) few bins need an exception, and format 3 is smaller than format 2."""
    n_exc_bins = n_bins = 0
    b2 = b3 = 0
    for tb in _tiles():
        st, _ = _streams(tb)
        n_exc_bins += int(st.exc_len.sum())
        n_bins += tb.n_outdoor * tb.n_az
        b2 += len(encode_tile(tb, level=19, version=2))
        b3 += len(encode_tile(tb, level=19, version=3))
    assert n_exc_bins / n_bins < 0.02, n_exc_bins / n_bins
    assert b3 < b2, (b3, b2)


def test_compiled_and_numpy_coders_give_the_same_streams_and_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled coder and numpy's write the same streams and read back the same runs, also where the bins
    follow no geometry (random winners: most bins are exceptions, most edges new) and at 30,000 bins."""
    pytest.importorskip("numba")
    for tb in [*_tiles(), _fine_bins_tile(), _tile_with_edges(300)]:
        st, args = _streams(tb)
        d = args[-1]
        runs = envelope.decode(*args[:-1], st, len(d.run_lengths))
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
        st_np = envelope.encode(*args[:-1], d.run_counts, d.run_lengths, d.run_edges)
        runs_np = envelope.decode(*args[:-1], st, len(d.run_lengths))
        monkeypatch.delenv("SHADOWMATCH_DECODER")
        for k in ("new_counts", "new_edges", "exc_counts", "exc_bin", "exc_len", "exc_edge"):
            np.testing.assert_array_equal(getattr(st, k), getattr(st_np, k), err_msg=k)
        assert runs is not None and runs_np is not None
        for got, got_np, want in zip(runs, runs_np, (d.run_counts, d.run_lengths, d.run_edges), strict=True):
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(got_np, want)


@pytest.mark.parametrize("n_az", [1, 2, 3, 4, 5])
def test_a_few_bins_round_trip_on_both_paths(n_az: int, monkeypatch: pytest.MonkeyPatch) -> None:
    tb = canyon_tile(n_side=6, n_az=n_az, seed=2)
    for decoder in ("default", "numpy"):
        if decoder == "numpy":
            monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
        got = decode_tile(encode_tile(tb, level=1, version=3)).boundaries
        np.testing.assert_array_equal(got.run_lengths, tb.run_lengths)
        np.testing.assert_array_equal(got.run_counts, tb.run_counts)


@settings(max_examples=60, deadline=None)
@given(random_tiles())
def test_round_trip_of_any_runs(tb: TileBoundaries) -> None:
    """Runs that follow no geometry (random winners per bin) still come back exactly: the exceptions carry them."""
    d = decode_tile(encode_tile(tb, level=3, version=3)).boundaries
    np.testing.assert_array_equal(d.run_counts, tb.run_counts)
    np.testing.assert_array_equal(d.run_lengths, tb.run_lengths)
    np.testing.assert_array_equal(d.run_edges < 0, tb.run_edges < 0)


@pytest.mark.parametrize("n_az", [1, 2, 3, 5, 8, 24, 360, 361, 720, 1000, 30000, 65535])
def test_bin_sines_and_cosines_are_within_two_ulp(n_az: int) -> None:
    """The spec's polynomial against the library's sin and cos of the bin centres: within 2 ulp of 1, and the
    quadrants' symmetries exact (each quadrant's values come from the same reduced angle)."""
    s, c = envelope.bin_sincos(n_az)
    ld = np.longdouble
    if np.finfo(ld).eps < 1e-18:  # x87 extended: the bin centres and their sines beyond float64's precision
        th = (2 * np.arange(n_az, dtype=ld) + 1) * ld("3.14159265358979323846264338327950288") / ld(n_az)
        tol = 2 * np.spacing(1.0)
    else:  # float64's own θ is off by up to half an ulp of 2π
        th, tol = (np.arange(n_az) + 0.5) * 2.0 * math.pi / n_az, 2 * np.spacing(1.0) + np.spacing(2 * math.pi)
    assert np.max(np.abs(s - np.sin(th).astype(np.float64))) <= tol
    assert np.max(np.abs(c - np.cos(th).astype(np.float64))) <= tol
    assert np.all(s * s + c * c <= 1.0 + 4 * np.spacing(1.0))
    if n_az % 4 == 0:  # θ and θ + π/2: sin(θ + π/2) = cos θ to the bit
        np.testing.assert_array_equal(s[n_az // 4:], c[: n_az - n_az // 4])


def test_section_sizes_are_the_body_section_by_section() -> None:
    tb = canyon_tile(n_side=12, n_az=360, seed=5, width_m=9.0)
    p = encode_tile(tb, level=9, version=3)
    h = read_header(p)
    sizes = section_sizes(tb, level=9, version=3)
    assert list(sizes) == ["outdoor mask", "ground heights", "edge table", "prediction frame",
                           *SECTION_NAMES[SECTION_NAMES.index("new-edge counts"):]]
    raw = zstandard.ZstdDecompressor().decompress(p[HEADER_SIZE:-4])
    assert sum(r for r, _ in sizes.values()) == len(raw) == h.raw_len
    assert sizes["new-edge counts"][0] == sizes["exception counts"][0] == 2 * h.n_outdoor
    assert sizes["exception bins"][0] == sizes["exception lengths"][0] == sizes["exception edges"][0]


def test_a_header_that_promises_more_runs_than_bins_is_refused() -> None:
    """n_runs beyond n_outdoor · n_az (what a decoder would allocate for) is refused from the header alone."""
    p = bytearray(encode_tile(canyon_tile(n_side=6, n_az=24, seed=1), level=3, version=3))
    fields = list(_HEADER.unpack_from(p, 0))
    fields[12] = fields[10] * fields[7] + 1  # n_runs = n_outdoor · n_az + 1
    _HEADER.pack_into(p, 0, *fields)
    import zlib

    p[-4:] = zlib.crc32(bytes(p[:-4])).to_bytes(4, "little")
    with pytest.raises(TileFormatError, match="header counts"):
        decode_tile(bytes(p))


def test_javascript_decoder_recovers_the_same_runs(tmp_path: Path) -> None:
    """The JS decoder's envelope gives the same runs as Python's: canyons, 30,000 bins, and random winners (mostly
    exceptions), where a decoder whose arithmetic differed from the spec's in one bit would give a bin another
    edge (the shared vectors hold three small format-3 tiles; this checks many more bins, and 1–5 bins a turn)."""
    want = {}
    tiles = _tiles() + [canyon_tile(n_side=24, n_az=360, seed=s, width_m=6.0 + s) for s in range(4)]
    tiles += [canyon_tile(n_side=6, n_az=n_az, seed=2) for n_az in (1, 2, 3, 5)]  # spans across bin 0 at few bins
    for i, tb in enumerate([*tiles, _fine_bins_tile(1), _tile_with_edges(300)]):
        p = encode_tile(tb, level=3, version=3)
        (tmp_path / f"t{i}.smsk").write_bytes(p)
        d = _read_boundaries(p)
        want[f"t{i}.smsk"] = [[int(v) for v in d.run_counts], [int(v) for v in d.run_lengths],
                              [int(v) for v in d.run_edges]]
    got = js_read_boundaries(tmp_path, "[Array.from(b.runCounts), Array.from(b.runLengths), Array.from(b.runEdges)]")
    assert got == want
    assert sum(len(v[1]) for v in want.values()) > 400_000
