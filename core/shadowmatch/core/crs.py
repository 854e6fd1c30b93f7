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


def _horizontal(c: Any) -> Any:
    """The horizontal part of a pyproj CRS: a compound CRS's non-vertical component, a 3D CRS made 2D."""
    if c.is_compound:
        for s in c.sub_crs_list:
            if not s.is_vertical:
                return s
    if len(c.axis_info) == 3 and not c.is_geographic:
        try:
            return c.to_2d()
        except Exception:  # pragma: no cover - pyproj versions without to_2d
            return c
    if c.is_geographic and len(c.axis_info) == 3:
        return c.to_2d()
    return c


@lru_cache(maxsize=32)
def _transformer(crs: str, inverse: bool, always_xy: bool = True) -> Any:
    try:
        import pyproj
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("projected CRSs need pyproj: pip install 'shadowmatch[worker]'") from exc
    try:
        src = _horizontal(pyproj.CRS.from_user_input(crs))
    except pyproj.exceptions.CRSError as exc:
        raise InputError(f"unknown CRS {crs!r}: {exc}") from None
    if inverse:
        return pyproj.Transformer.from_crs("EPSG:4326", src, always_xy=True)
    return pyproj.Transformer.from_crs(src, "EPSG:4326", always_xy=always_xy)


def to_lonlat(
    crs: str, x: ArrayLike, y: ArrayLike, *, axis_order: str = "xy", strict: bool = True
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(x, y) in ``crs`` to (lon, lat) [deg] on WGS84, vectorised (one pyproj call). Horizontal only: of
    a compound or 3D CRS its horizontal part is used.

    ``axis_order='xy'``: x is easting/longitude; ``'authority'``: the CRS's own axis order (GML
    posList). ``strict``: raise :class:`InputError` when a point does not convert (outside the CRS's
    area, or not finite); with ``strict=False`` such points come back non-finite (inf or NaN).
    """
    if axis_order not in ("xy", "authority"):
        raise InputError(f"axis_order must be 'xy' or 'authority', got {axis_order!r}")
    tr = _transformer(crs, False, axis_order == "xy")
    a, b = tr.transform(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
    lon, lat = (a, b) if axis_order == "xy" else (b, a)  # EPSG:4326 authority order is lat, lon
    lon = np.asarray(lon, dtype=np.float64)
    lat = np.asarray(lat, dtype=np.float64)
    if strict and not (np.all(np.isfinite(lon)) and np.all(np.isfinite(lat))):
        raise InputError(f"coordinates are outside the area of CRS {crs}")
    return lon, lat


def to_projected(crs: str, lon_deg: ArrayLike, lat_deg: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lon, lat) [deg] on WGS84 to (x, y) in ``crs`` (its horizontal part), x = easting/longitude."""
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
