"""Bounding boxes in degrees, ``(min_lon, min_lat, max_lon, max_lat)``: the one parser and check that the CLI's
``--bbox``, the server's ``?bbox=`` and the client's ``download_region`` share, so that a box means the same
everywhere. A box may be a point (min = max); one across the antimeridian is refused (split it at ±180°)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from shadowmatch.core.errors import InputError

__all__ = ["BBOX_FORM", "BBox", "check_bbox", "format_bbox", "parse_bbox"]

BBox = tuple[float, float, float, float]
"""(min_lon, min_lat, max_lon, max_lat) [deg]."""

BBOX_FORM = "min_lon,min_lat,max_lon,max_lat [deg]"


def _shown(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_bbox(values: Sequence[object]) -> BBox:
    """Four numbers as a :data:`BBox`, checked: finite, longitudes in [−180, 180], latitudes in [−90, 90],
    min ≤ max. Raises :class:`InputError` saying what is wrong."""
    if isinstance(values, str | bytes) or not isinstance(values, Sequence) or len(values) != 4:
        n = len(values) if isinstance(values, Sequence) and not isinstance(values, str | bytes) else None
        got = f"{n} values" if n is not None else _shown(values)
        raise InputError(f"bbox must be four numbers {BBOX_FORM}, got {got}")
    try:
        b = tuple(float(v) for v in values)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"bbox must be four numbers {BBOX_FORM}, got {_shown(list(values))}") from None
    if not all(math.isfinite(v) for v in b):
        raise InputError(f"bbox must be four finite numbers {BBOX_FORM}; NaN and infinity are not allowed")
    lo0, la0, lo1, la1 = b
    if not (-180.0 <= lo0 <= 180.0 and -180.0 <= lo1 <= 180.0 and -90.0 <= la0 <= 90.0 and -90.0 <= la1 <= 90.0):
        raise InputError(f"bbox must have longitudes in [-180, 180] and latitudes in [-90, 90], got {_shown(b)}")
    if lo0 > lo1:
        raise InputError(f"bbox min_lon {lo0} > max_lon {lo1}: boxes across the antimeridian are not supported; "
                         "split the box at ±180°")
    if la0 > la1:
        raise InputError(f"bbox min_lat {la0} > max_lat {la1}")
    return lo0, la0, lo1, la1


def parse_bbox(text: str) -> BBox:
    """``"min_lon,min_lat,max_lon,max_lat"`` [deg] as a checked :data:`BBox` (see :func:`check_bbox`)."""
    parts = text.split(",")
    if len(parts) != 4:
        raise InputError(f"bbox must be four comma-separated numbers {BBOX_FORM}, got {len(parts)} values in "
                         f"{_shown(text)}")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"bbox must be four comma-separated numbers {BBOX_FORM}, got {_shown(text)}") from None
    return check_bbox(values)


def format_bbox(bbox: BBox) -> str:
    """The text :func:`parse_bbox` reads back exactly (shortest round-tripping decimals)."""
    return ",".join(repr(float(v)) for v in bbox)
