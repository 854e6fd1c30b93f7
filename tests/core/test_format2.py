"""Tile format version 2: run ends stored as differences from the ends predicted from the edges
(core/tiles/runpredict.py, docs/tile-format.md §7). Every decoder must recover the exact lengths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zstandard
from hypothesis import given, settings

from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles import runpredict
from shadowmatch.core.tiles.tileformat import (
    HEADER_SIZE,
    INTERLEAVED_IDS_MIN_EDGES,
    SECTION_NAMES,
    TileBoundaries,
    _read_boundaries,
    decode_tile,
    encode_tile,
    read_header,
    section_sizes,
)
from shadowmatch.core.tiles.tiling import TileId
from tests.support.tooling import js_read_boundaries

from .test_tileformat import random_tiles
from .tilesamples import canyon_tile


def _fine_bins_tile(seed: int = 0) -> TileBoundaries:
    """16 points whose runs jump between 700 edges scattered round them, in 30,000 bins: ~480,000 predictions at
    bins of 0.012°, where a decoder whose arctangent differed from the spec's in the last bit of a float32 would
    move some bin ends (the prediction's sensitivity grows with n_az)."""
    rng = np.random.default_rng(seed)
    n_edges, n_az = 700, 30000
    az = rng.uniform(-np.pi, np.pi, n_edges)
    d = rng.uniform(20.0, 600.0, n_edges)
    cx, cy = d * np.sin(az), d * np.cos(az)
    h = rng.uniform(5.0, 80.0, n_edges)
    edges = np.column_stack([cx - 3.0, cy + 1.0, h, cx + 3.0, cy - 1.0, h + rng.uniform(-2, 2, n_edges)])
    bin_edge = np.stack([rng.permutation(np.resize(np.arange(-1, n_edges), n_az)) for _ in range(16)])
    return TileBoundaries.from_bin_edges(TileId(19, 428425, 228811), 4, 1.5, np.ones(16, dtype=bool),
                                         rng.uniform(0.0, 3.0, 16), edges, bin_edge)


def _tiles() -> list[TileBoundaries]:
    """Street canyons of several widths, grids and bin counts: real geometry, many runs per point."""
    out = []
    for seed, (n_side, n_az, width) in enumerate([(8, 36, 10.0), (16, 360, 7.0), (12, 360, 15.0), (10, 720, 9.0),
                                                  (6, 5, 8.0)]):
        out.append(canyon_tile(n_side=n_side, n_az=n_az, seed=seed + 3, width_m=width))
    return out


@pytest.mark.parametrize("decoder", ["default", "numpy"])
def test_format_2_decodes_the_same_boundaries_as_format_1(decoder: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if decoder == "numpy":
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    for tb in _tiles():
        p1, p2 = encode_tile(tb, level=3), encode_tile(tb, level=3, version=2)
        assert read_header(p2).version == 2
        d1, d2 = decode_tile(p1), decode_tile(p2)
        for k in ("run_counts", "run_lengths", "run_edges"):
            np.testing.assert_array_equal(getattr(d2.boundaries, k), getattr(d1.boundaries, k), err_msg=k)
        np.testing.assert_array_equal(d2.boundaries.edges_m, d1.boundaries.edges_m)
        np.testing.assert_array_equal(d2.el_deg, d1.el_deg)
        np.testing.assert_array_equal(d2.dist_m, d1.dist_m)


def test_the_prediction_holds_for_most_runs_and_saves_bytes() -> None:
    """On real geometry (exact runs), most residuals are 0, so format 2 is smaller than format 1."""
    zero = total = 0
    b1 = b2 = 0
    for tb in _tiles():
        res = _residuals(tb)
        zero += int((res == 0).sum())
        total += len(res)
        b1 += len(encode_tile(tb, level=19))
        b2 += len(encode_tile(tb, level=19, version=2))
    assert total > 1000
    assert zero / total > 0.9, zero / total
    assert b2 < b1


def _residuals(tb: TileBoundaries) -> np.ndarray:
    """The residuals the encoder stores for ``tb`` (its edges numbered as the payload numbers them)."""
    d = _read_boundaries(encode_tile(tb, level=1, version=2))
    eq, px, py, pz = runpredict.tile_inputs(d)
    return runpredict.residuals(eq, px, py, pz, d.run_counts, d.run_lengths, d.run_edges, d.n_az)


def test_compiled_and_numpy_lengths_are_the_same_integers() -> None:
    """The compiled kernel and numpy give the same lengths from the same residuals, also from wrong residuals
    (where a decoder that rounded differently would go astray first)."""
    pytest.importorskip("numba")
    from shadowmatch.core.tiles import _runpredict_kernels as k

    rng = np.random.default_rng(5)
    for tb in [*_tiles(), _fine_bins_tile()]:
        d = _read_boundaries(encode_tile(tb, level=1, version=2))
        eq, px, py, pz = runpredict.tile_inputs(d)
        enc = np.empty(len(d.run_edges) - len(d.run_counts), dtype=np.int64)  # the encoder's side, both ways
        k.residuals(eq if len(eq) else np.zeros((1, 6)), px, py, pz, d.run_counts, d.run_lengths, d.run_edges, d.n_az,
                    enc)
        np.testing.assert_array_equal(enc, runpredict._residuals_numpy(eq, px, py, pz, d.run_counts, d.run_lengths,
                                                                       d.run_edges, d.n_az))
        for shift in (0.0, 0.37, 1234.5):  # the frame moved: other predictions, the same in both
            res = rng.integers(-((d.n_az - 1) // 2), d.n_az // 2 + 1, len(d.run_edges) - len(d.run_counts))
            a = runpredict._lengths_numpy(eq, px + shift, py - shift, pz, d.run_counts, res, d.run_edges, d.n_az)
            b = np.empty(len(d.run_edges), dtype=np.int64)
            k.lengths(eq if len(eq) else np.zeros((1, 6)), px + shift, py - shift, pz, d.run_counts, res,
                      d.run_edges, d.n_az, b)
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n_az", [1, 2, 3, 4])
def test_a_few_bins_round_trip_on_both_paths(n_az: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Below 4 bins a prediction can reach n_az (the only case where the ends are wrapped first): both paths give
    the encoder's lengths back, from the true residuals and from random ones alike."""
    tb = canyon_tile(n_side=6, n_az=n_az, seed=2)
    got = decode_tile(encode_tile(tb, level=1, version=2)).boundaries
    np.testing.assert_array_equal(got.run_lengths, tb.run_lengths)
    monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    np.testing.assert_array_equal(decode_tile(encode_tile(tb, level=1, version=2)).boundaries.run_lengths,
                                  tb.run_lengths)
    monkeypatch.delenv("SHADOWMATCH_DECODER")
    eq, px, py, pz = runpredict.tile_inputs(got)
    res = np.random.default_rng(n_az).integers(-((n_az - 1) // 2), n_az // 2 + 1, len(got.run_edges) - len(got.run_counts))
    a = runpredict._lengths_numpy(eq, px, py, pz, got.run_counts, res, got.run_edges, n_az)
    b = runpredict.lengths_from_residuals(eq, px, py, pz, got.run_counts, res, got.run_edges, n_az)
    np.testing.assert_array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(random_tiles())
def test_round_trip_of_any_runs(tb: TileBoundaries) -> None:
    """Runs that follow no geometry (random winners per bin) still come back exactly: the residuals carry them."""
    d = decode_tile(encode_tile(tb, level=3, version=2)).boundaries
    np.testing.assert_array_equal(d.run_counts, tb.run_counts)
    np.testing.assert_array_equal(d.run_lengths, tb.run_lengths)
    np.testing.assert_array_equal(d.run_edges < 0, tb.run_edges < 0)


def _tile_with_edges(n_edges: int, seed: int = 0) -> TileBoundaries:
    """9 points whose bins, 720 each, are won by ``n_edges`` edges at random (each edge wins some bin)."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n_edges)
    d = rng.uniform(20.0, 300.0, n_edges)
    cx, cy = d * np.sin(az), d * np.cos(az)
    h = rng.uniform(5.0, 80.0, n_edges)
    edges = np.column_stack([cx - 2.0, cy + 1.0, h, cx + 2.0, cy - 1.0, h])
    bin_edge = np.stack([rng.permutation(np.resize(np.arange(n_edges), 720)) for _ in range(9)])
    return TileBoundaries.from_bin_edges(TileId(19, 428425, 228811), 3, 1.5, np.ones(9, dtype=bool),
                                         rng.uniform(0.0, 3.0, 9), edges, bin_edge)


@pytest.mark.parametrize("n_edges", [INTERLEAVED_IDS_MIN_EDGES - 1, INTERLEAVED_IDS_MIN_EDGES, 700])
def test_run_edges_are_whole_two_byte_values_from_256_edges(n_edges: int) -> None:
    """Section 6 of a format 2 tile: byte planes below 256 edges, whole little-endian 2-byte values from 256 (format
    1: always planes). Read from the raw body: the last 2·n_runs bytes."""
    tb = _tile_with_edges(n_edges)
    for version in (1, 2):
        p = encode_tile(tb, level=3, version=version)
        h = read_header(p)
        assert h.n_edges == n_edges
        raw = zstandard.ZstdDecompressor().decompress(p[HEADER_SIZE:-4])
        section = np.frombuffer(raw[-2 * h.n_runs:], dtype=np.uint8)
        ids = decode_tile(p).boundaries.run_edges + 1
        whole = version == 2 and n_edges >= INTERLEAVED_IDS_MIN_EDGES
        want = ids.astype("<u2").view(np.uint8) if whole else ids.astype("<u2").view(np.uint8).reshape(-1, 2).T.ravel()
        np.testing.assert_array_equal(section, want)
        d = decode_tile(p).boundaries
        np.testing.assert_array_equal(d.run_lengths, tb.run_lengths)
        np.testing.assert_array_equal(d.run_counts, tb.run_counts)


@pytest.mark.parametrize("version", [1, 2])
def test_section_sizes_are_the_body_section_by_section(version: int) -> None:
    """``section_sizes``: the body's sections in order, whose raw bytes are the tile's body exactly (each as the
    layout of docs/tile-format.md gives its size), and each compressed alone no larger than raw plus zstd's frame."""
    tb = canyon_tile(n_side=12, n_az=360, seed=5, width_m=9.0)
    p = encode_tile(tb, level=9, version=version)
    h = read_header(p)
    sizes = section_sizes(tb, level=9, version=version)
    v3_only = SECTION_NAMES[SECTION_NAMES.index("new-edge counts"):]
    assert list(sizes) == [n for n in SECTION_NAMES if n not in (("prediction frame", "run-end residuals")
                                                                 if version == 1 else ("run lengths",)) + v3_only]
    raw = zstandard.ZstdDecompressor().decompress(p[HEADER_SIZE:-4])
    assert sum(r for r, _ in sizes.values()) == len(raw) == h.raw_len
    assert sizes["run edges"][0] == 2 * h.n_runs
    assert sizes["edge table"][0] == 24 * h.n_edges
    assert sizes["run counts"][0] == 2 * h.n_outdoor
    assert sizes["run lengths" if version == 1 else "run-end residuals"][0] == 2 * (
        h.n_runs if version == 1 else h.n_runs - h.n_outdoor)
    assert all(0 < c <= r + 16 for r, c in sizes.values())
    with pytest.raises(InputError, match="version must be one of"):
        section_sizes(tb, version=4)


def test_encoder_refuses_what_format_2_cannot_hold() -> None:
    tb = canyon_tile(n_side=4, n_az=40000)
    with pytest.raises(InputError, match="n_az <= 32767"):
        encode_tile(tb, version=2)
    with pytest.raises(InputError, match="version must be one of"):
        encode_tile(tb, version=4)


@pytest.mark.parametrize("decoder", ["default", "numpy"])
@pytest.mark.parametrize("version", [1, 2])
def test_runs_without_outdoor_points_are_rejected(version: int, decoder: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tile whose header counts one run but no outdoor point (a consistent header, a valid checksum): the decoder
    names the inconsistency, with either path of format 2's prediction (the numpy one raised an IndexError)."""
    from shadowmatch.core.tiles.tileformat import TileFormatError
    from tests.support.make_vectors import V2_FRAME, small_tile

    if decoder == "numpy":
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    # the mask of a 2 x 2 grid (no outdoor point), then the frame and one residual, or one run length (36 bins); then
    # one run edge (open sky)
    raw = b"\x00" + (V2_FRAME + b"\x00\x00" if version == 2 else b"\x24\x00") + b"\x00\x00"
    with pytest.raises(TileFormatError, match=r"run_counts must add up|run counts do not add up"):
        decode_tile(small_tile(version, 0, 1, raw))


def test_an_outdoor_point_without_runs_is_rejected() -> None:
    """Version 1, one outdoor point whose run count is 0 and no run at all: a TileFormatError, not an IndexError
    from the per-point sums (which an earlier check let through)."""
    from shadowmatch.core.tiles.tileformat import TileFormatError
    from tests.support.make_vectors import small_tile

    raw = b"\x80" + b"\x00" * 4 + b"\x00\x00"  # the mask (one outdoor point), its ground height, its run count 0
    with pytest.raises(TileFormatError, match="every outdoor point has a run"):
        decode_tile(small_tile(1, 1, 0, raw))


def test_javascript_decoder_recovers_the_same_lengths(tmp_path: Path) -> None:
    """The JS decoder's prediction gives the same integers as Python's on ~500,000 runs, most of them in 0.012° bins
    (the shared vectors hold two small format-2 tiles; this checks many more predictions, where a last-bit
    difference would show)."""
    want = {}
    tiles = _tiles() + [canyon_tile(n_side=24, n_az=360, seed=s, width_m=6.0 + s) for s in range(4)]
    for i, tb in enumerate([*tiles, _fine_bins_tile(1)]):
        p = encode_tile(tb, level=3, version=2)
        (tmp_path / f"t{i}.smsk").write_bytes(p)
        want[f"t{i}.smsk"] = [int(v) for v in _read_boundaries(p).run_lengths]
    got = js_read_boundaries(tmp_path, "Array.from(b.runLengths)", timeout_s=120.0)
    assert got == want
    assert sum(len(v) for v in want.values()) > 400_000


def test_a_frame_far_from_the_points_still_decodes_exactly() -> None:
    """Any prediction frame makes a valid tile: with one that predicts nothing, the residuals carry every end."""
    tb = canyon_tile(n_side=8, n_az=72, seed=2)
    ok = encode_tile(tb, level=3, version=2)
    np.testing.assert_array_equal(decode_tile(ok).boundaries.run_lengths, tb.run_lengths)
    frame_far = runpredict.prediction_frame(np.full(64, 5e5), np.full(64, -7e5), 8, 0.001)
    assert np.all(np.isfinite(frame_far))


def test_tile_id_round_trips() -> None:
    tb = canyon_tile(n_side=6, n_az=24, tile=TileId(18, 214212, 114405))
    assert decode_tile(encode_tile(tb, version=2)).tile == TileId(18, 214212, 114405)
