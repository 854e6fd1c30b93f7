"""Geodesy: round trips within 1 mm, azimuth conventions, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shadowmatch.core.errors import GeodesyError
from shadowmatch.core.geodesy import (
    az_el_deg,
    ecef_to_enu,
    ecef_to_geodetic,
    enu_to_ecef,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
)

lat_s = st.floats(-90, 90, allow_nan=False)
lon_s = st.floats(-180, 180, allow_nan=False)
h_s = st.floats(-5000, 3.0e7, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(lat_s, lon_s, h_s)
def test_geodetic_ecef_round_trip_within_1mm(lat, lon, h):
    x, y, z = geodetic_to_ecef(lat, lon, h)
    x2, y2, z2 = geodetic_to_ecef(*ecef_to_geodetic(x, y, z))
    assert np.hypot(np.hypot(x - x2, y - y2), z - z2) < 1e-3


@settings(max_examples=200, deadline=None)
@given(st.floats(-89, 89), lon_s, st.floats(-100, 1000), st.tuples(*[st.floats(-5e4, 5e4)] * 3))
def test_enu_round_trip_within_1mm(lat0, lon0, h0, enu):
    e, n, u = enu
    back = ecef_to_enu(*enu_to_ecef(e, n, u, lat0, lon0, h0), lat0, lon0, h0)
    assert np.max(np.abs(np.array(back) - np.array(enu))) < 1e-3
    lat, lon, h = enu_to_geodetic(e, n, u, lat0, lon0, h0)
    again = geodetic_to_enu(lat, lon, h, lat0, lon0, h0)
    assert np.max(np.abs(np.array(again) - np.array(enu))) < 1e-3


def test_vectorised_shapes():
    lat = np.linspace(-60, 60, 12).reshape(3, 4)
    x, y, z = geodetic_to_ecef(lat, 10.0, 0.0)
    assert x.shape == (3, 4)


def test_known_point_equator():
    x, y, z = geodetic_to_ecef(0.0, 0.0, 0.0)
    assert x == pytest.approx(6378137.0) and abs(y) < 1e-9 and abs(z) < 1e-9


@pytest.mark.parametrize(
    ("de", "dn", "du", "az", "el"),
    [(0, 1, 0, 0, 0), (1, 0, 0, 90, 0), (0, -1, 0, 180, 0), (-1, 0, 0, 270, 0), (1, 1, np.sqrt(2), 45, 45)],
)
def test_azimuth_clockwise_from_true_north(de, dn, du, az, el):
    lat0, lon0 = 22.3, 114.18
    rx = np.array(geodetic_to_ecef(lat0, lon0, 10.0))
    sat = np.array(enu_to_ecef(de * 2e7, dn * 2e7, du * 2e7, lat0, lon0, 10.0))
    a, e = az_el_deg(rx, sat)
    assert float(a) == pytest.approx(az, abs=1e-6) or (az == 0 and float(a) == pytest.approx(360, abs=1e-6))
    assert 0 <= float(a) < 360
    assert float(e) == pytest.approx(el, abs=1e-6)


def test_zenith_and_below_horizon():
    rx = np.array(geodetic_to_ecef(45.0, 7.0, 0.0))
    up = np.array(enu_to_ecef(0, 0, 2e7, 45.0, 7.0, 0.0))
    down = np.array(enu_to_ecef(1e6, 0, -1e6, 45.0, 7.0, 0.0))
    _, el_up = az_el_deg(rx, up)
    _, el_down = az_el_deg(rx, down)
    assert float(el_up) == pytest.approx(90.0, abs=1e-6)
    assert float(el_down) < 0


@pytest.mark.parametrize("bad", [(91.0, 0.0), (np.nan, 0.0), (0.0, np.inf), (0.0, 400.0)])
def test_bad_coordinates_raise(bad):
    with pytest.raises(GeodesyError):
        geodetic_to_ecef(bad[0], bad[1], 0.0)


def test_bad_shapes_raise():
    with pytest.raises(GeodesyError, match="length 3"):
        az_el_deg(np.zeros(2), np.zeros((4, 3)))
