"""What a building can be: the bounds every loader and :class:`~shadowmatch.worker.model.Building`
check, so that a corrupt file is a counted skip or a clear :class:`~shadowmatch.core.errors.ModelError`,
never a silently wrong archive (a roof at 1e9 m is not open sky), and so that a loader's cost per
vertex stays bounded (a ring that would take ``shapely.make_valid`` minutes is not repaired).

The bounds are generous on purpose: they catch corruption (a wrong digit, an overflowed integer, a
wrong CRS), not unusual buildings.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64

__all__ = [
    "MAX_BUILDING_HEIGHT_M",
    "MAX_FOOTPRINT_WIDTH_M",
    "MAX_HEIGHT_M",
    "MAX_REPAIR_CROSSINGS",
    "MIN_HEIGHT_M",
    "SKIP_COORDINATE",
    "SKIP_FOOTPRINT",
    "SKIP_HEIGHT",
    "SKIP_TALL",
    "SKIP_TANGLE",
    "TangledRingError",
    "crossings_exceed",
    "height_problem",
    "lonlat_width_m",
]

MIN_HEIGHT_M = -1000.0
"""Lowest height [m, any datum] a base, roof or vertex may have (the Dead Sea shore is at −430 m)."""
MAX_HEIGHT_M = 10_000.0
"""Highest height [m, any datum] (Everest is 8,849 m)."""
MAX_BUILDING_HEIGHT_M = 1_200.0
"""Largest roof height above its own base [m] (the tallest building, Burj Khalifa, is 828 m)."""
MAX_FOOTPRINT_WIDTH_M = 10_000.0
"""Largest east/north extent of one building's footprint [m]."""
MAX_REPAIR_CROSSINGS = 64
"""Self-intersections a footprint ring may have and still be repaired (``shapely.make_valid``, whose cost
grows with the square of the crossings); more, and the ring is skipped and counted."""

SKIP_HEIGHT = f"implausible height (outside {MIN_HEIGHT_M:.0f} to {MAX_HEIGHT_M:.0f} m)"
SKIP_TALL = f"implausible height (more than {MAX_BUILDING_HEIGHT_M:.0f} m above its base)"
SKIP_FOOTPRINT = f"implausible footprint (wider than {MAX_FOOTPRINT_WIDTH_M / 1000:.0f} km)"
SKIP_COORDINATE = "coordinate outside the valid lon/lat range"
SKIP_TANGLE = "self-intersecting polygon too complex to repair"


class TangledRingError(ValueError):
    """A footprint ring crosses itself more than :data:`MAX_REPAIR_CROSSINGS` times."""


def height_problem(base_h_m: float, roof_h_m: float | None, z_m: F64 | None = None) -> str | None:
    """Why these heights [m] cannot be a building (one of the ``SKIP_*`` texts), or None."""
    hs = [base_h_m] + ([] if roof_h_m is None else [roof_h_m])
    if not all(math.isfinite(h) for h in hs):
        return "NaN or infinite coordinate"
    lo, hi = min(hs), max(hs)
    if z_m is not None and len(z_m):
        if not np.isfinite(z_m).all():
            return "NaN or infinite coordinate"
        lo, hi = min(lo, float(z_m.min())), max(hi, float(z_m.max()))
    if lo < MIN_HEIGHT_M or hi > MAX_HEIGHT_M:
        return SKIP_HEIGHT
    if hi - base_h_m > MAX_BUILDING_HEIGHT_M:
        return SKIP_TALL
    return None


def lonlat_width_m(lonlat_deg: F64) -> float:
    """East/north extent [m] (the larger) of (k, ≥2) lon/lat [deg] points, on a sphere (good to 1 %)."""
    if len(lonlat_deg) == 0:
        return 0.0
    lo = lonlat_deg[:, :2].min(axis=0)
    hi = lonlat_deg[:, :2].max(axis=0)
    lat_m = 111_195.0 * float(hi[1] - lo[1])
    cos_lat = max(math.cos(math.radians(min(abs(lo[1]), abs(hi[1])))), 1e-6)
    lon_m = 111_195.0 * float(hi[0] - lo[0]) * cos_lat
    return max(lat_m, lon_m)


def crossings_exceed(ring_m: F64, budget: int = MAX_REPAIR_CROSSINGS) -> bool:
    """Whether a closed ring (k, ≥2) [m] (closing vertex dropped) crosses itself more than ``budget``
    times: pairs of non-adjacent edges that touch, counted with an STRtree in chunks that stop as soon as
    the budget is spent, so the cost is bounded (a ring tracing one square 2,500 times answers in ms)."""
    import shapely

    n = len(ring_m)
    if n < 4:
        return False
    xy = np.ascontiguousarray(ring_m[:, :2], dtype=np.float64)
    segs = shapely.linestrings(np.stack([xy, np.roll(xy, -1, axis=0)], axis=1))
    tree = shapely.STRtree(segs)
    count = 0
    chunk = 64
    for start in range(0, n, chunk):
        idx = np.arange(start, min(n, start + chunk))
        qi, other = tree.query(segs[idx], predicate="intersects")
        a = idx[qi]
        keep = (other > a + 1) & ~((a == 0) & (other == n - 1))
        count += int(np.count_nonzero(keep))
        if count > budget:
            return True
    return False


def footprint_width_m(footprint: Any) -> float:
    """East/north extent [m] (the larger) of a shapely footprint in the local frame."""
    x0, y0, x1, y1 = footprint.bounds
    return max(x1 - x0, y1 - y0)
