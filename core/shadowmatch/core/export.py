"""Fixes as plain records and as GeoJSON (RFC 7946), for notebooks, GIS tools and web maps.

Standard library and the core's geodesy only: a thin client has these too. Tables come from the records
(``pandas.DataFrame(fix_records(fixes))``, or :func:`shadowmatch.evaluation.frames.fixes_frame` in the
tools, which sets the column types)::

    from shadowmatch.core.export import fixes_geojson
    json.dump(fixes_geojson(fixes, ellipses=True), open("fixes.geojson", "w"))

Every fix becomes one Feature (in input order): a Point ``[lon, lat]`` for a fix with a position, a
``null`` geometry for one without (``ok: false``; GeoJSON allows it), so features and epochs stay one to one.
Non-finite numbers become ``null`` (JSON has no NaN). With ``ellipses=True`` a fix with an error ellipse gets
a second Feature, the Polygon of its 95 % ellipse (the 1-σ ellipse scaled by √χ²₂(0.95) = 2.4477), marked
``"kind": "ellipse95"``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from shadowmatch.core.match.fix import Fix

__all__ = ["ELLIPSE95_SCALE", "ellipse_ring", "fix_records", "fixes_geojson", "nan_to_null"]

ELLIPSE95_SCALE = math.sqrt(-2.0 * math.log(0.05))
"""√χ²₂(0.95): the 1-σ ellipse of a 2-D normal scaled to hold 95 % of the probability (2.4477)."""


def nan_to_null(v: Any) -> Any:
    """A JSON-safe copy of ``v`` (dicts, lists and tuples followed): non-finite floats become None, as JSON has no
    NaN or Infinity (the CLI's exports and the HTTP API's answers alike)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: nan_to_null(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [nan_to_null(x) for x in v]
    return v


def fix_records(fixes: Iterable[Fix], *, json_safe: bool = False) -> list[dict[str, Any]]:
    """One dict per fix, with every field of :class:`~shadowmatch.core.match.fix.Fix` (``utc`` a ``datetime``;
    ``json_safe=True``: ISO 8601 strings and no NaN, as the HTTP API sends them)."""
    if json_safe:
        return [nan_to_null(f.model_dump(mode="json")) for f in fixes]
    return [f.model_dump() for f in fixes]


def ellipse_ring(fix: Fix, n: int = 48) -> list[list[float]] | None:
    """The closed ring ``[[lon, lat], …]`` (n + 1 points, counterclockwise) of the fix's 95 % ellipse; None
    without a position or an ellipse."""
    a, b, az = fix.ellipse_semi_major_m, fix.ellipse_semi_minor_m, fix.ellipse_azimuth_deg
    if (fix.lat_deg is None or fix.lon_deg is None or a is None or b is None or az is None
            or not all(math.isfinite(v) for v in (a, b, az))):
        return None
    from shadowmatch.core.geodesy import enu_to_geodetic

    th = math.radians(az)  # semi-major axis azimuth, clockwise from north
    ring: list[list[float]] = []
    for k in range(n + 1):
        t = 2.0 * math.pi * (k % n) / n
        # along, across the axis; counterclockwise in (east, north), as RFC 7946 wants exterior rings
        u, v = ELLIPSE95_SCALE * a * math.cos(t), -ELLIPSE95_SCALE * b * math.sin(t)
        e = u * math.sin(th) + v * math.cos(th)
        nn = u * math.cos(th) - v * math.sin(th)
        lat, lon, _ = enu_to_geodetic(e, nn, 0.0, fix.lat_deg, fix.lon_deg, 0.0)
        ring.append([round(float(lon), 9), round(float(lat), 9)])
    return ring


def fixes_geojson(fixes: Iterable[Fix], *, ellipses: bool = False) -> dict[str, Any]:
    """A GeoJSON FeatureCollection of fixes (see the module): properties are the fix's fields except the
    coordinates, plus ``index`` (position in the input) and ``kind`` (``"fix"`` or ``"ellipse95"``)."""
    features: list[dict[str, Any]] = []
    for i, f in enumerate(fixes):
        props = nan_to_null(f.model_dump(mode="json", exclude={"lat_deg", "lon_deg"}))
        geom: dict[str, Any] | None = None
        if f.lat_deg is not None and f.lon_deg is not None and math.isfinite(f.lat_deg) and math.isfinite(f.lon_deg):
            coords = [f.lon_deg, f.lat_deg]
            if f.h_m is not None and math.isfinite(f.h_m):
                coords.append(f.h_m)
            geom = {"type": "Point", "coordinates": coords}
        features.append({"type": "Feature", "geometry": geom, "properties": {"index": i, "kind": "fix", **props}})
        if ellipses:
            ring = ellipse_ring(f)
            if ring is not None:
                features.append({
                    "type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                    "properties": {"index": i, "kind": "ellipse95", "utc": props.get("utc"),
                                   "radius95_m": props.get("radius95_m")},
                })
    return {"type": "FeatureCollection", "features": features}
