"""Tile math: bbox covering, grid points, nearest point, clear errors at the antimeridian and poles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from shadowmatch.core.errors import GeodesyError, InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.tiles.tiling import MAX_LAT_DEG, TileId, TileScheme

SCHEME = TileScheme(19, 64)


def test_for_spacing_hong_kong():
    s = TileScheme.for_spacing(1.0, 22.3)
    assert s.zoom == 19 and 60 <= s.points_per_side <= 80
    t = s.tiles_for_bbox(114.177, 22.299, 114.177, 22.299)[0]
    sx, sy = s.spacing_m(t)
    assert sx == pytest.approx(1.0, abs=0.02) and sy == pytest.approx(1.0, abs=0.02)


@settings(max_examples=150, deadline=None)
@given(
    st.floats(-179.9, 179.8),
    st.floats(-84.0, 84.0),
    st.floats(1e-6, 0.004),
    st.floats(1e-6, 0.004),
    st.lists(st.tuples(st.floats(0, 1), st.floats(0, 1)), min_size=1, max_size=20),
)
def test_tiles_of_bbox_cover_every_point(lon0, lat0, dlon, dlat, fracs):
    tiles = set(SCHEME.tiles_for_bbox(lon0, lat0, lon0 + dlon, lat0 + dlat))
    for fx, fy in fracs:
        lon, lat = lon0 + fx * dlon, lat0 + fy * dlat
        tile, idx = SCHEME.nearest_point(lon, lat)
        assert tile in tiles
        assert 0 <= idx < 64 * 64


@settings(max_examples=100, deadline=None)
@given(st.floats(-179.9, 179.9), st.floats(-80, 80))
def test_nearest_point_is_within_half_a_spacing(lon, lat):
    tile, idx = SCHEME.nearest_point(lon, lat)
    plon, plat = SCHEME.point_lonlat(tile)
    e, n, _ = geodetic_to_enu(lat, lon, 0.0, plat[idx], plon[idx], 0.0)
    sx, sy = SCHEME.spacing_m(tile)
    assert abs(e) <= sx / 2 * 1.001 + 1e-6 and abs(n) <= sy / 2 * 1.001 + 1e-6


def test_point_layout_row_major_from_northwest():
    tile = SCHEME.tiles_for_bbox(114.17, 22.30, 114.17, 22.30)[0]
    lon, lat = SCHEME.point_lonlat(tile)
    assert lon.shape == (64 * 64,)
    assert lon[1] > lon[0] and lat[64] < lat[0]
    b = SCHEME.tile_bounds(tile)
    assert b[0] < lon.min() < lon.max() < b[2] and b[1] < lat.min() < lat.max() < b[3]
    e, n = SCHEME.point_enu(tile)
    assert abs(e.mean()) < 1e-3 and abs(n.mean()) < 0.05  # the frame is centred on the tile


def test_antimeridian_rejected_with_clear_error():
    with pytest.raises(GeodesyError, match="antimeridian"):
        SCHEME.tiles_for_bbox(179.9, 0.0, -179.9, 0.1)


@pytest.mark.parametrize("lat", [90.0, -89.0, MAX_LAT_DEG])
def test_poles_rejected(lat):
    with pytest.raises(GeodesyError, match="poles"):
        SCHEME.tiles_for_bbox(0.0, 0.0, 0.1, lat)


def test_tile_cap_and_bad_ids():
    with pytest.raises(InputError, match="limit"):
        SCHEME.tiles_for_bbox(0.0, 0.0, 1.0, 1.0, max_tiles=10)
    with pytest.raises(InputError):
        TileId.parse("19/abc/1")
    with pytest.raises(InputError):
        TileId.checked(3, 8, 0)
    with pytest.raises(InputError, match="zoom"):
        SCHEME.check_tile(TileId(18, 1, 1))
    assert TileId.parse("19/5/7") == TileId(19, 5, 7)


@settings(max_examples=100, deadline=None)
@given(st.floats(-179.9, 179.9), st.floats(-80, 80))
def test_pixel_round_trip(lon, lat):
    px, py = SCHEME.lonlat_to_pixel(lon, lat)
    lon2, lat2 = SCHEME.pixel_to_lonlat(px, py)
    assume(np.isfinite(lon2))
    assert abs(lon2 - lon) < 1e-9 and abs(lat2 - lat) < 1e-9


@pytest.mark.parametrize(("z", "n", "x", "y"), [(16, 64, 53550, 28600), (19, 6, 428425, 228811),
                                                (12, 33, 100, 4000), (16, 2, 0, 65535), (3, 5, 7, 0)])
def test_point_positions_separable_is_bit_identical_to_per_point(z: int, n: int, x: int, y: int) -> None:
    """point_positions evaluates lon per column and lat per row; the result is bit for bit the per-point
    evaluation (point_lonlat and geodetic_to_enu over all N² points), which the worker and decoders share."""
    sc = TileScheme(z, n)
    t = TileId(z, x, y)
    lon, lat = sc.point_lonlat(t)
    lon_c, lat_c = sc.tile_center(t)
    e, nn, _ = geodetic_to_enu(lat, lon, 0.0, lat_c, lon_c, 0.0)
    got = sc.point_positions(t)
    for g, w in zip(got, (lon, lat, e, nn), strict=True):
        assert g.shape == (n * n,) and g.dtype == np.float64
        assert np.array_equal(g, w)
