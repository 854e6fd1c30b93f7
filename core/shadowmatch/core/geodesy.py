"""WGS84 geodesy: geodetic ↔ ECEF ↔ local ENU, and satellite azimuth/elevation.

All functions are vectorised over numpy arrays (any broadcastable shapes) and take and return
degrees and metres. Heights here are ellipsoidal (``h_ell_m``) unless a caller says otherwise: the
transforms are purely geometric, so a model in MSL heights stays in MSL heights through ENU as long as
the origin is given in the same datum (a few metres of datum offset changes nothing in an azimuth
and less than 1e-6 rad in an elevation).

Conventions: azimuth is clockwise from true north in [0, 360) [deg]; elevation is
above the local horizontal (normal to the ellipsoid) in [-90, 90] [deg]; ENU axes are east, north, up.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import GeodesyError

__all__ = [
    "WGS84_A_M",
    "WGS84_B_M",
    "WGS84_E2",
    "WGS84_F",
    "az_el_deg",
    "ecef_point_to_geodetic",
    "ecef_to_enu",
    "ecef_to_geodetic",
    "enu_rotation",
    "enu_to_ecef",
    "enu_to_geodetic",
    "geodetic_to_ecef",
    "geodetic_to_enu",
    "validate_lat_lon",
]

WGS84_A_M = 6378137.0
"""Semi-major axis of WGS84 [m]."""
WGS84_F = 1.0 / 298.257223563
"""Flattening of WGS84 [-]."""
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
"""Semi-minor axis of WGS84 [m]."""
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
"""First eccentricity squared of WGS84 [-]."""
_EP2 = WGS84_E2 / (1.0 - WGS84_E2)



def _f64(a: ArrayLike) -> F64:
    return np.asarray(a, dtype=np.float64)


def validate_lat_lon(lat_deg: ArrayLike, lon_deg: ArrayLike) -> None:
    """Raise :class:`GeodesyError` unless every latitude is in [-90, 90] and longitude in [-180, 360]."""
    if isinstance(lat_deg, float | int) and isinstance(lon_deg, float | int):  # the common scalar case, fast
        if -90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 360.0:
            return
    lat = _f64(lat_deg)
    lon = _f64(lon_deg)
    if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon))):
        raise GeodesyError("latitude and longitude must be finite numbers (got NaN or infinity)")
    if np.any(np.abs(lat) > 90.0):
        raise GeodesyError(f"latitude must be in [-90, 90] deg, got {float(np.max(np.abs(lat)))!r}")
    if np.any((lon < -180.0) | (lon > 360.0)):
        raise GeodesyError("longitude must be in [-180, 360] deg")


def geodetic_to_ecef(lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike) -> tuple[F64, F64, F64]:
    """Geodetic WGS84 (lat [deg], lon [deg], ellipsoidal height [m]) to ECEF (x, y, z) [m]."""
    validate_lat_lon(lat_deg, lon_deg)
    lat = np.radians(_f64(lat_deg))
    lon = np.radians(_f64(lon_deg))
    h = _f64(h_m)
    sin_lat = np.sin(lat)
    cos_lat = np.cos(lat)
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    x = (n + h) * cos_lat * np.cos(lon)
    y = (n + h) * cos_lat * np.sin(lon)
    z = (n * (1.0 - WGS84_E2) + h) * sin_lat
    return x, y, z


class _Ops(NamedTuple):
    """The elementary functions one algorithm below runs on: numpy's (arrays) or math's (one point)."""

    sin: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    hypot: Callable[[Any, Any], Any]
    degrees: Callable[[Any], Any]


_NP_OPS = _Ops(np.sin, np.cos, np.sqrt, np.arctan2, np.hypot, np.degrees)
_MATH_OPS = _Ops(math.sin, math.cos, math.sqrt, math.atan2, math.hypot, math.degrees)


def _to_geodetic(x: Any, y: Any, z: Any, m: _Ops) -> tuple[Any, Any, Any]:
    """Bowring's parametric-latitude guess, then Newton iterations lat = atan((z + e2 N sin lat) / p)."""
    p = m.hypot(x, y)
    lon = m.atan2(y, x)
    beta = m.atan2(z * WGS84_A_M, p * WGS84_B_M)
    lat = m.atan2(z + _EP2 * WGS84_B_M * m.sin(beta) ** 3, p - WGS84_E2 * WGS84_A_M * m.cos(beta) ** 3)
    for _ in range(3):
        sin_lat = m.sin(lat)
        n = WGS84_A_M / m.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
        lat = m.atan2(z + WGS84_E2 * n * sin_lat, p)
    sin_lat = m.sin(lat)
    cos_lat = m.cos(lat)
    n = WGS84_A_M / m.sqrt(1.0 - WGS84_E2 * sin_lat * sin_lat)
    # Height: well conditioned both near the equator and near the poles.
    h = p * cos_lat + z * sin_lat - n * (1.0 - WGS84_E2 * sin_lat * sin_lat)
    return m.degrees(lat), m.degrees(lon), h


def ecef_to_geodetic(x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike) -> tuple[F64, F64, F64]:
    """ECEF (x, y, z) [m] to geodetic WGS84 (lat [deg], lon [deg] in (-180, 180], h [m]).

    Bowring's initial guess followed by Newton iterations on the latitude: better than 0.1 mm for
    heights from -10 km to geostationary orbit.
    """
    x = _f64(x_m)
    y = _f64(y_m)
    z = _f64(z_m)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        raise GeodesyError("ECEF coordinates must be finite numbers")
    lat, lon, h = _to_geodetic(x, y, z, _NP_OPS)
    return lat, lon, h


def ecef_point_to_geodetic(x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
    """:func:`ecef_to_geodetic` of one point, as Python floats (the same algorithm on ``math``: about ten
    times faster than the array version for a single point, e.g. inside a per-epoch solver loop)."""
    x, y, z = float(x_m), float(y_m), float(z_m)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise GeodesyError("ECEF coordinates must be finite numbers")
    lat, lon, h = _to_geodetic(x, y, z, _MATH_OPS)
    return float(lat), float(lon), float(h)


def enu_rotation(lat0_deg: float, lon0_deg: float) -> F64:
    """(3, 3) ECEF → ENU rotation at (lat0, lon0) [deg]: rows are the east, north and up unit vectors in
    ECEF, so ``enu = R @ d_ecef`` and ``cov_enu = R @ cov_ecef @ R.T``."""
    lat = np.radians(lat0_deg)
    lon = np.radians(lon0_deg)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    return np.array(
        [
            [-so, co, 0.0],
            [-sl * co, -sl * so, cl],
            [cl * co, cl * so, sl],
        ]
    )


def _origin(lat0_deg: float, lon0_deg: float, h0_m: float) -> tuple[F64, F64]:
    validate_lat_lon(lat0_deg, lon0_deg)
    x0, y0, z0 = geodetic_to_ecef(lat0_deg, lon0_deg, h0_m)
    return np.array([x0, y0, z0], dtype=np.float64), enu_rotation(lat0_deg, lon0_deg)


def ecef_to_enu(
    x_m: ArrayLike, y_m: ArrayLike, z_m: ArrayLike, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[F64, F64, F64]:
    """ECEF points to local east, north, up [m] about the origin (lat0, lon0, h0)."""
    o, r = _origin(lat0_deg, lon0_deg, h0_m)
    dx = _f64(x_m) - o[0]
    dy = _f64(y_m) - o[1]
    dz = _f64(z_m) - o[2]
    e = r[0, 0] * dx + r[0, 1] * dy
    n = r[1, 0] * dx + r[1, 1] * dy + r[1, 2] * dz
    u = r[2, 0] * dx + r[2, 1] * dy + r[2, 2] * dz
    return e, n, u


def enu_to_ecef(
    e_m: ArrayLike, n_m: ArrayLike, u_m: ArrayLike, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[F64, F64, F64]:
    """Local east, north, up [m] about (lat0, lon0, h0) to ECEF [m]."""
    o, r = _origin(lat0_deg, lon0_deg, h0_m)
    e, n, u = _f64(e_m), _f64(n_m), _f64(u_m)
    x = o[0] + r[0, 0] * e + r[1, 0] * n + r[2, 0] * u
    y = o[1] + r[0, 1] * e + r[1, 1] * n + r[2, 1] * u
    z = o[2] + r[1, 2] * n + r[2, 2] * u
    return x, y, z


def geodetic_to_enu(
    lat_deg: ArrayLike, lon_deg: ArrayLike, h_m: ArrayLike, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[F64, F64, F64]:
    """Geodetic points to local ENU [m] about (lat0, lon0, h0)."""
    return ecef_to_enu(*geodetic_to_ecef(lat_deg, lon_deg, h_m), lat0_deg, lon0_deg, h0_m)


def enu_to_geodetic(
    e_m: ArrayLike, n_m: ArrayLike, u_m: ArrayLike, lat0_deg: float, lon0_deg: float, h0_m: float
) -> tuple[F64, F64, F64]:
    """Local ENU [m] about (lat0, lon0, h0) to geodetic (lat [deg], lon [deg], h [m])."""
    return ecef_to_geodetic(*enu_to_ecef(e_m, n_m, u_m, lat0_deg, lon0_deg, h0_m))


def az_el_deg(rx_ecef_m: ArrayLike, sat_ecef_m: ArrayLike) -> tuple[F64, F64]:
    """Azimuth [deg, clockwise from true north, in [0, 360)] and elevation [deg] of satellites.

    ``rx_ecef_m``: (3,) or (..., 3) receiver ECEF [m]; ``sat_ecef_m``: (..., 3) satellite ECEF [m],
    broadcastable against the receiver. Elevation is measured from the plane normal to the
    ellipsoid at the receiver.
    """
    rx = _f64(rx_ecef_m)
    sat = _f64(sat_ecef_m)
    if rx.shape[-1] != 3 or sat.shape[-1] != 3:
        raise GeodesyError("receiver and satellite positions must have a last axis of length 3 (x, y, z)")
    lat, lon, _ = ecef_to_geodetic(rx[..., 0], rx[..., 1], rx[..., 2])
    lat_r = np.radians(lat)
    lon_r = np.radians(lon)
    d: Any = sat - rx
    sl, cl = np.sin(lat_r), np.cos(lat_r)
    so, co = np.sin(lon_r), np.cos(lon_r)
    e = -so * d[..., 0] + co * d[..., 1]
    n = -sl * co * d[..., 0] - sl * so * d[..., 1] + cl * d[..., 2]
    u = cl * co * d[..., 0] + cl * so * d[..., 1] + sl * d[..., 2]
    az = np.degrees(np.arctan2(e, n)) % 360.0
    az = np.where(az >= 360.0, 0.0, az)
    el = np.degrees(np.arctan2(u, np.hypot(e, n)))
    return np.asarray(az, dtype=np.float64), np.asarray(el, dtype=np.float64)
