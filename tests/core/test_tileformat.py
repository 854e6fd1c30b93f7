"""Tile format v1: golden bytes, round trips, and every malformed payload raises its specific error."""

from __future__ import annotations

import hashlib
import struct
import zlib

import numpy as np
import pytest
import zstandard
from hypothesis import given, settings
from hypothesis import strategies as st

from shadowmatch.core.errors import (
    BadMagicError,
    ChecksumError,
    InputError,
    TileFormatError,
    TruncatedTileError,
    UnsupportedVersionError,
)
from shadowmatch.core.tiles.edges import OPEN_SKY, brute_force_bin_edges
from shadowmatch.core.tiles.tileformat import (
    HEADER_SIZE,
    TileBoundaries,
    decode_tile,
    encode_tile,
    read_header,
)
from shadowmatch.core.tiles.tiling import TileId, TileScheme

from .tilesamples import canyon_tile

# Golden vector: canyon_tile() encoded by format v1 (zstd level 19). The decoder must read these
# bytes forever; the encoder must reproduce the same header and the same uncompressed body.
GOLDEN_HEX = (
    "534d534b010000001300000089890600cb7d030008002400e8030000dc0500001000000011000000dc00000092010000"
    "7005000028b52ffd607004450c0066513d2c50573a302a43509c4522624e65ffdeaae0e02233ce63dbcfd5cadaef7174"
    "07b8d93a1b13894413b237d932ed36003a0027002c8ec3718bd460ba4b53992cb1f3c4d2603068aaaf30588458b1582a"
    "a64eb516d7feabbdb5f55d26569a610efd14c2d7cd376a2180876435cdf3cc7990338a9ee70b048688d6c92e58c5f30a"
    "6a5c7035dec3b6b890f1a3934c7aa75529a542516606d486d453e58a190787c5c2708801655bfc63fb37b6ddf86fdb7f"
    "bfc7dbd6f61dfbb7dd17b73dee7b1b5bdbb81cdfef129364bf7f032f51c19fcffec79fc4005cfe6626fc03c1cd15ad82"
    "73b401d204d4b1eb5f4bb2e23bdaaeaf0844cedde51f47a0915c8e4aa692d6aa1c708c14561dd9dde80f0d082af8059b"
    "c1bce0946e73f9083122e831212798413c681f789e3fc4dcca44bf06584a8f8d94718169a546b79083886c26685bda0a"
    "1872cacc6ab41a3079f4021d640aba40d7930e61425937c44f98c22f783a313047eb5c9744f76e1a3be4a79038e3c5ae"
    "0e03a3978b034fefd5a80e3f8b0661d102109b193f02222b5249"
)
GOLDEN_RAW_SHA256 = "67ff4e88a968ae4924d4580a98f8d1f3028f3c3dc7803b466bbfcdbcab2233f3"
GOLDEN = bytes.fromhex(GOLDEN_HEX)


def _raw_body(payload: bytes) -> bytes:
    return zstandard.ZstdDecompressor().decompress(payload[HEADER_SIZE:-4])


def test_golden_vector_decodes_to_the_sample():
    tb = canyon_tile()
    d = decode_tile(GOLDEN)
    got = d.boundaries
    assert got.tile == TileId(19, 428425, 228811)
    assert got.points_per_side == 8 and got.n_az == 36 and got.height_above_ground_m == 1.5
    np.testing.assert_array_equal(got.outdoor, tb.outdoor)
    np.testing.assert_allclose(got.ground_h_m, tb.ground_h_m, atol=5e-4)
    np.testing.assert_array_equal(got.run_counts, tb.run_counts)
    np.testing.assert_array_equal(got.run_lengths, tb.run_lengths)
    assert d.el_deg.shape == (16, 36) and d.el_deg.dtype == np.float32
    assert float(d.el_deg[0, 0]) == pytest.approx(66.80561, abs=1e-3)


def test_encoder_reproduces_golden_header_and_body():
    p = encode_tile(canyon_tile())
    assert p[:HEADER_SIZE - 8] == GOLDEN[:HEADER_SIZE - 8]  # all but the compressed length fields
    assert hashlib.sha256(_raw_body(p)).hexdigest() == GOLDEN_RAW_SHA256
    assert struct.unpack_from("<I", p, len(p) - 4)[0] == zlib.crc32(p[:-4])


def test_decode_matches_brute_force_geometry():
    tb = canyon_tile(n_side=8, n_az=360)
    d = decode_tile(encode_tile(tb))
    scheme = TileScheme(19, 8)
    e, n = scheme.point_enu(tb.tile)
    idx = np.flatnonzero(tb.outdoor)
    _, el, dist = brute_force_bin_edges(e[idx], n[idx], tb.ground_h_m + 1.5, tb.edges_m, 360)
    assert np.max(np.abs(d.el_deg - el)) < 0.01
    finite = np.isfinite(dist)
    np.testing.assert_array_equal(np.isfinite(d.dist_m), finite)
    assert np.max(np.abs(d.dist_m[finite] - dist[finite])) < 0.01


@pytest.mark.parametrize("n_az", [360, 90, 7])
def test_compiled_and_numpy_elevations_agree(monkeypatch: pytest.MonkeyPatch, n_az: int) -> None:
    """With numba installed the elevations and distances are evaluated by core/tiles/fastdecode.py;
    ``SHADOWMATCH_DECODER=numpy`` takes the numpy path. Both agree within 5e-5° and 1e-4 of the distance (open sky
    in the same bins), and with the brute force within 1e-3° and 1 cm."""
    from shadowmatch.core.tiles import fastdecode

    tb = canyon_tile(n_side=12, n_az=n_az)
    payload = encode_tile(tb)
    monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    assert not fastdecode.available()
    d_np = decode_tile(payload)
    el_np, dist_np = d_np.el_deg, d_np.dist_m
    monkeypatch.delenv("SHADOWMATCH_DECODER")
    if not fastdecode.available():
        pytest.skip("numba is not installed: only the numpy path exists here")
    d_fast = decode_tile(payload)
    el_fast, dist_fast = d_fast.el_deg, d_fast.dist_m
    assert el_fast.dtype == np.float32 and el_fast.shape == el_np.shape
    assert dist_fast.dtype == np.float32 and dist_fast.shape == dist_np.shape
    assert np.max(np.abs(el_fast - el_np)) < 5e-5
    finite = np.isfinite(dist_np)
    assert finite.any() and (~finite).any()
    np.testing.assert_array_equal(np.isfinite(dist_fast), finite)
    assert np.max(np.abs(dist_fast[finite] / dist_np[finite] - 1.0)) < 1e-4
    scheme = TileScheme(19, 12)
    e, n = scheme.point_enu(tb.tile)
    idx = np.flatnonzero(tb.outdoor)
    _, el, dist = brute_force_bin_edges(e[idx], n[idx], tb.ground_h_m + 1.5, tb.edges_m, n_az)
    assert np.max(np.abs(el_fast - el)) < 1e-3
    np.testing.assert_array_equal(np.isfinite(dist), finite)
    assert np.max(np.abs(dist_fast[finite] - dist[finite])) < 0.01


@pytest.mark.parametrize("raise_m", [0.7, -0.4, 25.0])
def test_compiled_and_numpy_raised_elevations_agree(monkeypatch: pytest.MonkeyPatch, raise_m: float) -> None:
    """An antenna above (or below) the grid height: the compiled ``el_deg_raised`` agrees with the numpy path within
    5e-5°, and raising lowers every bin (lowering raises it)."""
    from shadowmatch.core.tiles import fastdecode

    payload = encode_tile(canyon_tile(n_side=12, n_az=360))
    monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    el_np = decode_tile(payload).el_deg_raised(raise_m)
    monkeypatch.delenv("SHADOWMATCH_DECODER")
    if not fastdecode.available():
        pytest.skip("numba is not installed: only the numpy path exists here")
    d = decode_tile(payload)
    el_fast = d.el_deg_raised(raise_m)
    assert el_fast.dtype == np.float32 and el_fast.shape == el_np.shape
    assert np.max(np.abs(el_fast - el_np)) < 5e-5
    moved = el_fast - d.el_deg
    assert (moved <= 1e-5).all() if raise_m > 0 else (moved >= -1e-5).all()
    assert np.abs(moved).max() > 0.1


def test_compiled_decoder_gives_every_bin_its_own_runs_values_with_short_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Real LoD2 tiles have mostly one- and two-bin runs; the compiled decoder finds each bin's run from marks at
    the runs' first bins. Random runs of 1-3 bins (and some long ones, open sky among them) over a ring of walls:
    every bin's tan el and 1 / d, formed per run in float64 as the decoder forms them, match the compiled values
    (the distances to the bit, the elevations within 2e-5° of the float64 arctangent, raised ones too)."""
    from shadowmatch.core.tiles import fastdecode
    from shadowmatch.core.tiles.tileformat import _bin_sincos

    monkeypatch.delenv("SHADOWMATCH_DECODER", raising=False)
    if not fastdecode.available():
        pytest.skip("numba is not installed: only the numpy path exists here")
    rng = np.random.default_rng(7)
    ang = np.sort(rng.uniform(0, 2 * np.pi, 60))
    r_m = rng.uniform(15, 80, 60)
    h_m = rng.uniform(5, 120, 60)
    x, y = r_m * np.cos(ang), r_m * np.sin(ang)
    edges = np.column_stack([x, y, h_m, np.roll(x, -1), np.roll(y, -1), np.roll(h_m, -1) + 3.0])
    n_side, n_az = 6, 360
    outdoor = np.ones(n_side * n_side, dtype=bool)
    counts, lengths = [], []
    for _ in range(n_side * n_side):
        ln: list[int] = []
        while sum(ln) < n_az:
            ln.append(int(rng.integers(1, 4)) if rng.random() < 0.9 else int(rng.integers(10, 60)))
        ln[-1] -= sum(ln) - n_az
        if ln[-1] < 1:
            ln.pop()
            ln[-1] += n_az - sum(ln)
        counts.append(len(ln))
        lengths += ln
    ids = rng.integers(-1, len(edges), len(lengths))  # -1: open sky
    tb = TileBoundaries(tile=TileId(19, 428425, 228811), points_per_side=n_side, n_az=n_az,
                        height_above_ground_m=1.5, outdoor=outdoor, ground_h_m=np.full(n_side * n_side, 2.0),
                        edges_m=edges, run_counts=np.array(counts), run_lengths=np.array(lengths),
                        run_edges=ids)
    d = decode_tile(encode_tile(tb, level=3))
    got = d.boundaries
    assert (got.run_lengths <= 3).mean() > 0.5
    e = got.edges_m[np.maximum(got.run_edges, 0)]
    px, py = np.repeat(d.east_m, got.run_counts), np.repeat(d.north_m, got.run_counts)
    pz = np.repeat(got.ground_h_m + got.height_above_ground_m, got.run_counts)
    ax, ay = e[:, 0] - px, e[:, 1] - py
    ex, ey = e[:, 3] - e[:, 0], e[:, 4] - e[:, 1]
    ha, dz = e[:, 2] - pz, e[:, 5] - e[:, 2]
    cross = ax * ey - ay * ex
    ok = (got.run_edges >= 0) & (np.abs(cross) >= 1e-12)
    inv = 1.0 / np.where(ok, cross, 1.0)
    coef = [np.where(ok, v, 0.0) for v in ((ha * ey - dz * ay) * inv, (dz * ax - ha * ex) * inv, ey * inv, -ex * inv)]
    sin_c, cos_c = _bin_sincos(n_az)
    a, b, g, dd = (np.repeat(c, got.run_lengths).reshape(-1, n_az) for c in coef)
    w32 = (g * sin_c + dd * cos_c).astype(np.float32)
    with np.errstate(divide="ignore"):
        dist = np.where(w32 > 0, np.float32(1.0) / w32, np.float32(np.inf))
    np.testing.assert_array_equal(d.dist_m, dist)
    t32 = np.maximum(a * sin_c + b * cos_c, 0.0).astype(np.float32)
    assert np.max(np.abs(d.el_deg - np.degrees(np.arctan(t32.astype(np.float64))))) < 2e-5
    t_raised = np.maximum(a * sin_c + b * cos_c - 0.7 * np.maximum(g * sin_c + dd * cos_c, 0.0), 0.0)
    t_raised = t_raised.astype(np.float32).astype(np.float64)
    assert np.max(np.abs(d.el_deg_raised(0.7) - np.degrees(np.arctan(t_raised)))) < 2e-5
    assert (t32 == 0).any() and (t32 > 1).any()


def test_compiled_elevations_are_within_2e_5_deg_of_the_exact_arctangent(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled decoder forms tan el per run in float64 and takes its arctangent in float32 (atan t up to 45°,
    90° − atan(1/t) above): within 2e-5° of the float64 arctangent of the same runs, on both sides of 45° and up
    to the vertical."""
    from shadowmatch.core.tiles import fastdecode
    from shadowmatch.core.tiles.tileformat import _bin_sincos, run_el_coefficients

    monkeypatch.delenv("SHADOWMATCH_DECODER", raising=False)
    if not fastdecode.available():
        pytest.skip("numba is not installed: only the numpy path exists here")
    tb = canyon_tile(n_side=16, n_az=360)
    d = decode_tile(encode_tile(tb))
    got = d.boundaries
    pz = got.ground_h_m + got.height_above_ground_m
    alpha, beta = run_el_coefficients(np.repeat(d.east_m, got.run_counts), np.repeat(d.north_m, got.run_counts),
                                      np.repeat(pz, got.run_counts), got.edges_m, got.run_edges)
    sin_c, cos_c = _bin_sincos(360)
    t = np.maximum(np.repeat(alpha, got.run_lengths).reshape(-1, 360) * sin_c
                   + np.repeat(beta, got.run_lengths).reshape(-1, 360) * cos_c, 0.0)
    exact = np.degrees(np.arctan(t))
    assert (t == 0).any() and ((t > 0) & (t < 1)).any() and (t > 1).any() and exact.max() > 80.0
    assert np.max(np.abs(d.el_deg - exact)) < 2e-5


def test_deterministic_bytes():
    assert encode_tile(canyon_tile(seed=3)) == encode_tile(canyon_tile(seed=3))


def test_unused_edges_are_dropped():
    tb = canyon_tile()
    extra = np.vstack([tb.edges_m, [[500.0, 500.0, 1.0, 501.0, 500.0, 1.0]]])
    tb2 = TileBoundaries(**{**tb.__dict__, "edges_m": extra})
    assert encode_tile(tb2) == encode_tile(tb)


@st.composite
def random_tiles(draw):
    n_side = draw(st.integers(2, 6))
    n_az = draw(st.sampled_from([4, 36, 72, 360]))
    n_pts = n_side * n_side
    outdoor = np.array(draw(st.lists(st.booleans(), min_size=n_pts, max_size=n_pts)))
    n_out = int(outdoor.sum())
    n_edges = draw(st.integers(0, 6))
    coord = st.floats(-200, 200, allow_nan=False, width=32)
    edges = np.array(draw(st.lists(st.tuples(*[coord] * 6), min_size=n_edges, max_size=n_edges)), dtype=np.float64)
    edges = edges.reshape(-1, 6)
    bins = draw(st.lists(st.integers(-1, n_edges - 1), min_size=n_out * n_az, max_size=n_out * n_az))
    bin_edge = np.array(bins, dtype=np.int64).reshape(n_out, n_az)
    ground = np.array(draw(st.lists(st.floats(-50, 500, width=32), min_size=n_out, max_size=n_out)))
    tile = TileId(10, draw(st.integers(0, 1023)), draw(st.integers(0, 1023)))
    return TileBoundaries.from_bin_edges(tile, n_side, 1.5, outdoor, ground, edges, bin_edge)


@settings(max_examples=80, deadline=None)
@given(random_tiles())
def test_round_trip_exact_up_to_quantum(tb):
    d = decode_tile(encode_tile(tb, level=3)).boundaries
    np.testing.assert_array_equal(d.outdoor, tb.outdoor)
    np.testing.assert_array_equal(d.run_counts, tb.run_counts)
    np.testing.assert_array_equal(d.run_lengths, tb.run_lengths)
    assert np.max(np.abs(d.ground_h_m - tb.ground_h_m), initial=0) <= 0.0005 + 1e-9
    # edges are renumbered by first use; compare through the runs
    a = np.where(tb.run_edges[:, None] >= 0, tb.edges_m[np.maximum(tb.run_edges, 0)], np.nan) if len(tb.edges_m) else None
    if a is not None and len(d.edges_m):
        b = np.where(d.run_edges[:, None] >= 0, d.edges_m[np.maximum(d.run_edges, 0)], np.nan)
        assert np.nanmax(np.abs(a - b), initial=0) <= 0.0005 + 1e-6
    np.testing.assert_array_equal(d.run_edges < 0, tb.run_edges < 0)


def _many_edges_tile(n_edges: int, seed: int = 0) -> TileBoundaries:
    """A 4 × 4 tile whose points use ``n_edges`` wall tops scattered round them, each point's runs in random order."""
    rng = np.random.default_rng(seed)
    az = rng.uniform(-np.pi, np.pi, n_edges)
    d = rng.uniform(20.0, 600.0, n_edges)
    cx, cy = d * np.sin(az), d * np.cos(az)
    edges = np.column_stack([cx - 0.5, cy, np.full(n_edges, 30.0), cx + 0.5, cy, np.full(n_edges, 31.0)])
    n_az = 720
    bin_edge = np.stack([rng.permutation(np.resize(np.arange(n_edges), n_az)) for _ in range(16)])
    return TileBoundaries.from_bin_edges(TileId(19, 1000, 1000), 4, 1.5, np.ones(16, dtype=bool), np.zeros(16),
                                         edges, bin_edge)


@pytest.mark.parametrize("n_edges", [512, 513, 700])
def test_a_dense_tile_numbers_its_edges_by_azimuth(n_edges):
    """From AZIMUTH_ORDER_MIN_EDGES used edges on, the table is in order of the midpoints' azimuth (below it, first
    use); either way every run decodes to the same segment."""
    from shadowmatch.core.tiles.tileformat import AZIMUTH_ORDER_MIN_EDGES

    tb = _many_edges_tile(n_edges)
    payload = encode_tile(tb, level=3)
    assert payload == encode_tile(tb, level=3)  # deterministic
    d = decode_tile(payload).boundaries
    assert len(d.edges_m) == n_edges
    mid = 0.5 * (d.edges_m[:, [0, 1]] + d.edges_m[:, [3, 4]])
    az = np.arctan2(mid[:, 0], mid[:, 1])
    if n_edges >= AZIMUTH_ORDER_MIN_EDGES:
        assert np.all(np.diff(az) > -1e-6)  # (whole µrad, then distance)
    else:
        first = tb.run_edges[np.sort(np.unique(tb.run_edges, return_index=True)[1])]
        np.testing.assert_allclose(d.edges_m, tb.edges_m[first], atol=0.0005 + 1e-9)
    np.testing.assert_array_equal(d.run_lengths, tb.run_lengths)
    a, b = tb.edges_m[tb.run_edges], d.edges_m[d.run_edges]
    assert np.abs(a - b).max() <= 0.0005 + 1e-9


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.3, 80), st.floats(0.0, 359.99), st.floats(-20, 20), st.floats(0.5, 100), st.floats(2.0, 60),
)
def test_elevation_error_within_stated_bound(dist_m, az_deg, slope_m, wall_len_m, height_m):
    """Quantisation (1 mm) keeps elevation error ≤ 0.25° for edges at least 0.3 m away."""
    th = np.radians(az_deg)
    ux, uy = np.sin(th), np.cos(th)
    cx, cy = ux * dist_m, uy * dist_m
    a = [cx - uy * wall_len_m / 2, cy + ux * wall_len_m / 2, height_m + slope_m * 0.01]
    b = [cx + uy * wall_len_m / 2, cy - ux * wall_len_m / 2, height_m]
    edges = np.array([a + b]) + np.array([[0.0004, -0.0003, 0.0002, -0.0004, 0.0001, 0.0003]])
    tile = TileId(19, 1000, 1000)
    scheme = TileScheme(19, 2)
    e, n = scheme.point_enu(tile)
    edges[:, [0, 3]] += e[0]
    edges[:, [1, 4]] += n[0]
    outdoor = np.array([True, False, False, False])
    be, el, _ = brute_force_bin_edges(e[:1], n[:1], np.array([1.5]), edges, 360)
    tb = TileBoundaries.from_bin_edges(tile, 2, 1.5, outdoor, np.array([0.0]), edges, be)
    d = decode_tile(encode_tile(tb, level=1))
    assert np.max(np.abs(d.el_deg - el)) <= 0.25


def test_open_sky_is_zero_elevation_infinite_distance():
    tile = TileId(12, 3, 4)
    outdoor = np.ones(4, dtype=bool)
    tb = TileBoundaries.from_bin_edges(tile, 2, 1.5, outdoor, np.zeros(4), np.zeros((0, 6)),
                                       np.full((4, 8), OPEN_SKY))
    d = decode_tile(encode_tile(tb))
    assert np.all(d.el_deg == 0) and np.all(np.isinf(d.dist_m))


def test_all_indoor_tile():
    tb = TileBoundaries.from_bin_edges(TileId(12, 3, 4), 2, 1.5, np.zeros(4, bool), np.zeros(0),
                                       np.zeros((0, 6)), np.zeros((0, 360), dtype=np.int64))
    d = decode_tile(encode_tile(tb))
    assert d.el_deg.shape == (0, 360)


# --- malformed payloads ---------------------------------------------------------------------------


def test_truncated_payloads_raise_truncated():
    for cut in (0, 3, 5, 20, HEADER_SIZE, len(GOLDEN) // 2, len(GOLDEN) - 1):
        with pytest.raises(TruncatedTileError):
            decode_tile(GOLDEN[:cut])


def test_wrong_magic():
    with pytest.raises(BadMagicError):
        decode_tile(b"PNG\x00" + GOLDEN[4:])
    with pytest.raises(BadMagicError):
        decode_tile(b"\x89PNG\r\n\x1a\n" + bytes(100))


def test_future_version():
    future = GOLDEN[:4] + struct.pack("<H", 4) + GOLDEN[6:]
    with pytest.raises(UnsupportedVersionError, match="version 4"):
        decode_tile(future)


@pytest.mark.parametrize("pos", [8, 12, 30, HEADER_SIZE + 1, HEADER_SIZE + 50, -10, -1])
def test_flipped_bits_raise_checksum_error(pos):
    b = bytearray(GOLDEN)
    b[pos] ^= 0x10
    with pytest.raises(ChecksumError):
        decode_tile(bytes(b))


def test_trailing_bytes_rejected():
    with pytest.raises(TileFormatError, match="trailing"):
        decode_tile(GOLDEN + b"\x00")


def test_valid_crc_but_inconsistent_body_is_rejected():
    """A payload rebuilt with a correct checksum around a wrong body still never yields garbage."""
    raw = bytearray(_raw_body(GOLDEN))
    raw[-1] ^= 0x7F  # an edge id beyond the table
    body = zstandard.ZstdCompressor().compress(bytes(raw))
    header = bytearray(GOLDEN[:HEADER_SIZE])
    struct.pack_into("<I", header, 44, len(body))
    blob = bytes(header) + body
    forged = blob + struct.pack("<I", zlib.crc32(blob))
    with pytest.raises(TileFormatError):
        decode_tile(forged)


def test_header_reports_counts():
    h = read_header(GOLDEN)
    assert (h.n_outdoor, h.n_az, h.points_per_side) == (16, 36, 8)


def test_encoder_rejects_inconsistent_input():
    tb = canyon_tile()
    bad = TileBoundaries(**{**tb.__dict__, "run_lengths": tb.run_lengths + 1})
    with pytest.raises(InputError, match="n_az"):
        encode_tile(bad)
    nan = TileBoundaries(**{**tb.__dict__, "ground_h_m": tb.ground_h_m * np.nan})
    with pytest.raises(InputError, match="finite"):
        encode_tile(nan)


@pytest.mark.parametrize("version", [1, 2, 3])
def test_a_tile_of_more_bins_than_a_decoder_allocates_for_is_not_written(version: int) -> None:
    """n_outdoor · n_az above 2^28 bins (a GiB of float32 elevations): the encoder refuses it with a clear error
    (the decoders refuse such a header: the shared vector ``too_many_bins``)."""
    from shadowmatch.core.tiles.tileformat import MAX_BINS

    n_out, n_az = 4097, 65535
    assert n_out * n_az > MAX_BINS
    outdoor = np.zeros(65 * 65, dtype=bool)
    outdoor[:n_out] = True
    tb = TileBoundaries(tile=TileId(19, 428425, 228811), points_per_side=65, n_az=n_az, height_above_ground_m=1.5,
                        outdoor=outdoor, ground_h_m=np.zeros(n_out), edges_m=np.zeros((0, 6)),
                        run_counts=np.ones(n_out, np.int64), run_lengths=np.full(n_out, n_az, np.int64),
                        run_edges=np.full(n_out, OPEN_SKY, np.int64))
    with pytest.raises(InputError, match="at most 268,435,456 bins"):
        encode_tile(tb, version=version)
