"""Projected CRS → WGS84 and meridian convergence: azimuths in shadowmatch are true-north."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyproj")

from shadowmatch.core.crs import convergence_deg, to_lonlat, to_projected
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu


def test_round_trip_lv95():
    x, y = np.array([2683000.0, 2700000.0]), np.array([1248000.0, 1250000.0])
    lon, lat = to_lonlat("EPSG:2056", x, y)
    assert 8.4 < lon[0] < 8.7 and 47.3 < lat[0] < 47.5  # Zurich
    x2, y2 = to_projected("EPSG:2056", lon, lat)
    # CH1903+ → WGS84 is a datum shift whose inverse pyproj applies to ~1 mm
    assert np.max(np.abs(x2 - x)) < 5e-3 and np.max(np.abs(y2 - y)) < 5e-3


def test_convergence_sign_and_size_utm():
    # UTM 50N, central meridian 117° E. At the central meridian grid north is true north; 3° west of it
    # at 22° N, γ ≈ Δλ·sin φ ≈ -1.1° (grid north points west of true north).
    lon = np.array([117.0, 114.0])
    x, y = to_projected("EPSG:32650", lon, np.array([22.3, 22.3]))
    g = convergence_deg("EPSG:32650", x, y)
    assert abs(g[0]) < 1e-6
    assert g[1] == pytest.approx(-3.0 * np.sin(np.radians(22.3)), abs=0.02)


def test_grid_east_wall_has_true_azimuth_shifted_by_convergence():
    """A direction that is grid-north in a projected CRS is γ degrees east of true north."""
    x0, y0 = to_projected("EPSG:32650", np.array([114.0]), np.array([22.3]))
    lon, lat = to_lonlat("EPSG:32650", np.array([x0[0], x0[0]]), np.array([y0[0], y0[0] + 100.0]))
    e, n, _ = geodetic_to_enu(lat[1], lon[1], 0.0, lat[0], lon[0], 0.0)
    true_az = np.degrees(np.arctan2(e, n)) % 360
    g = convergence_deg("EPSG:32650", x0, y0)[0]
    assert (true_az - g + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-3)


def test_unknown_crs_is_a_clear_error():
    with pytest.raises(InputError, match="unknown CRS"):
        to_lonlat("EPSG:99999999", [0.0], [0.0])


def test_axis_order_compound_crs_and_strict():
    x, y = np.array([2683000.0]), np.array([1248000.0])
    lon, lat = to_lonlat("EPSG:2056", x, y)
    # a compound CRS (LV95 + LN02 height) converts through its horizontal part
    lon_c, lat_c = to_lonlat("EPSG:2056+5728", x, y)
    assert np.array_equal(lon_c, lon) and np.array_equal(lat_c, lat)
    # the CRS's own axis order: EPSG:4326 is (lat, lon), EPSG:3035 (LAEA Europe) is (northing, easting)
    lon4, lat4 = to_lonlat("EPSG:4326", lat, lon, axis_order="authority")
    assert np.allclose(lon4, lon, atol=1e-12) and np.allclose(lat4, lat, atol=1e-12)
    e, n = to_projected("EPSG:3035", lon, lat)
    lon5, lat5 = to_lonlat("EPSG:3035", n, e, axis_order="authority")
    assert np.allclose(lon5, lon, atol=1e-9) and np.allclose(lat5, lat, atol=1e-9)
    with pytest.raises(InputError, match="axis_order"):
        to_lonlat("EPSG:2056", x, y, axis_order="yx")
    # a point that does not convert: an error, or with strict=False a non-finite result
    with pytest.raises(InputError, match="outside the area"):
        to_lonlat("EPSG:2056", np.array([np.nan]), y)
    lon6, _ = to_lonlat("EPSG:2056", np.array([np.nan, x[0]]), np.r_[y, y], strict=False)
    assert not np.isfinite(lon6[0]) and lon6[1] == lon[0]
