"""Projected CRS → WGS84 through pyproj, and meridian convergence.

A projected CRS's grid north differs from true north by the meridian convergence γ (up to a few
degrees away from the central meridian). shadowmatch never takes azimuths in a projected grid:
coordinates go grid → lon/lat → local ENU, whose north is true north, so convergence is handled by
construction. :func:`convergence_deg` reports γ for diagnostics and tests: a direction with grid
azimuth A has true azimuth A + γ, where γ is the true azimuth of grid north [deg], positive
when grid north points east of true north.

pyproj is imported lazily (it is a worker dependency, not a thin-client one).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shadowmatch.core.errors import InputError

__all__ = ["convergence_deg", "to_lonlat", "to_projected"]


@lru_cache(maxsize=32)
def _transformer(crs: str, inverse: bool) -> Any:
    try:
        import pyproj
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("projected CRSs need pyproj: pip install 'shadowmatch[worker]'") from exc
    try:
        src = pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"unknown CRS {crs!r}: {exc}") from None
    if inverse:
        return pyproj.Transformer.from_crs("EPSG:4326", src, always_xy=True)
    return pyproj.Transformer.from_crs(src, "EPSG:4326", always_xy=True)


def to_lonlat(crs: str, x: ArrayLike, y: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Projected (x, y) in ``crs`` to (lon, lat) [deg] on WGS84. Horizontal only."""
    lon, lat = _transformer(crs, False).transform(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    if not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
        raise InputError(f"coordinates are outside the area of CRS {crs}")
    return lon, lat


def to_projected(crs: str, lon_deg: ArrayLike, lat_deg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lon, lat) [deg] on WGS84 to projected (x, y) in ``crs``."""
    x, y = _transformer(crs, True).transform(np.asarray(lon_deg, dtype=np.float64), np.asarray(lat_deg, dtype=np.float64))
    return np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)


def convergence_deg(crs: str, x: ArrayLike, y: ArrayLike, step_m: float = 1.0) -> NDArray[np.float64]:
    """True azimuth [deg] of grid north at projected points (x, y): positive east of true north.

    Computed numerically: the point ``step_m`` grid-north of (x, y) is mapped to lon/lat and its
    true azimuth from (x, y) taken in the local ENU frame.
    """
    from shadowmatch.core.geodesy import geodetic_to_enu

    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    lon0, lat0 = to_lonlat(crs, xa, ya)
    lon1, lat1 = to_lonlat(crs, xa, ya + step_m)
    out = np.empty(np.shape(lon0), dtype=np.float64)
    for i in np.ndindex(out.shape):
        e, n, _ = geodetic_to_enu(lat1[i], lon1[i], 0.0, float(lat0[i]), float(lon0[i]), 0.0)
        out[i] = np.degrees(np.arctan2(e, n))
    return out
