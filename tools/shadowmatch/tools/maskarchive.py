"""A horizon-mask table as a skymask archive, for ``shadowmatch match --skymask table.csv``: a receiver without a
3D model whose sky is known at its place (a sky-camera survey, an RTK base station's horizon mask, or
``shadowmatch skymask --format csv`` of an archive).

The table (:func:`read_skymask_csv`) has one row per azimuth: ``az_deg`` and ``el_deg`` (the boundary's
elevation there) and, optionally, ``dist_m`` (read and checked, not used: see below). It describes the sky *at
one place*: :func:`archive_from_skymask` puts that place at ``(lat, lon)`` (by default the median initial fix of
the epochs) and turns each azimuth bin's obstruction into a horizontal edge :data:`MASK_DIST_M` away, so far that
every grid point of the search area sees the same mask (the parallax across 100 m is 0.06°, far inside a bin's
±0.5°: the bin's own edge is exactly the one its ray meets, no search needed), and writes a normal archive.
Matching then runs as with any archive: visibility scoring against the mask, the C/N0 model, ranging. A single
mask cannot say how the sky changes across the area (the table's distances would only hold at its one place),
so every candidate has the same sky: the visibility term cannot move a fix; it still tells each satellite's line
of sight, which the ranging and the quality use.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError

__all__ = ["MASK_DIST_M", "MAX_EL_DEG", "MAX_SPREAD_M", "SkymaskTable", "archive_from_skymask", "read_skymask_csv"]

MASK_DIST_M = 100_000.0
"""Distance [m] of the mask's edges from its place (see the module)."""
MAX_EL_DEG = 89.5
"""Mask elevations are clamped here."""
_MAX_EDGE_H_M = 1_800_000.0
"""Highest edge [m]: the tile format stores coordinates as i32 millimetres (±2,147 km). Steep bins get their edge
nearer (at 89.5°, 15.7 km: still a parallax of at most 0.37° across 100 m)."""
MAX_SPREAD_M = 500.0
"""The epochs' initial fixes may spread this far [m] from the mask's place: a mask describes one place."""

_AZ = ("az_deg", "azimuth_deg", "azimuth", "az")
_EL = ("el_deg", "elevation_deg", "elevation", "el", "elev")
_DIST = ("dist_m", "distance_m", "distance", "dist")


@dataclass(frozen=True)
class SkymaskTable:
    """A horizon mask resampled to ``n_az`` bins: ``el_deg`` (n_az,) at the bin centres (k + ½)·360/n_az,
    ``dist_m`` (n_az,) with NaN where the table gave none."""

    el_deg: F64
    dist_m: F64

    @property
    def n_az(self) -> int:
        return len(self.el_deg)


def _column(header: list[str], names: tuple[str, ...], what: str, required: bool) -> int | None:
    low = [h.strip().lower() for h in header]
    for n in names:
        if n in low:
            return low.index(n)
    if required:
        raise InputError(f"the skymask table has no {what} column: its header is {header}; "
                         f"name one of {', '.join(names)}")
    return None


def read_skymask_csv(text: str, *, n_az: int = 360, source: str = "the skymask table") -> SkymaskTable:
    """Parse a CSV horizon mask (see the module) and resample it to ``n_az`` bins (the nearest row in azimuth,
    circularly). Raises :class:`InputError` for a missing column, a value out of range, or fewer than 4 rows."""
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{source} is empty")
    header, body = rows[0], rows[1:]
    ia = _column(header, _AZ, "azimuth", True)
    ie = _column(header, _EL, "elevation", True)
    idist = _column(header, _DIST, "distance", False)
    assert ia is not None and ie is not None
    az, el, dist = [], [], []
    for k, r in enumerate(body, start=2):
        try:
            a, e = float(r[ia]), float(r[ie])
            d = float(r[idist]) if idist is not None and idist < len(r) and r[idist].strip() else math.nan
        except (ValueError, IndexError):
            raise InputError(f"{source}, line {k}: not numbers: {','.join(r)[:80]!r}") from None
        if not (math.isfinite(a) and math.isfinite(e)) or not -90.0 <= e <= 90.0:
            raise InputError(f"{source}, line {k}: elevation {e} is not in [-90, 90] (or a value is not finite)")
        if not (math.isnan(d) or (math.isfinite(d) and d > 0)):
            raise InputError(f"{source}, line {k}: dist_m {d} must be > 0 (or empty for open sky)")
        az.append(a % 360.0)
        el.append(max(0.0, e))
        dist.append(d)
    if len(az) < 4:
        raise InputError(f"{source} has {len(az)} rows; a horizon mask needs at least 4 azimuths")
    a_deg = np.asarray(az)
    centres = (np.arange(n_az) + 0.5) * 360.0 / n_az
    diff = np.abs((centres[:, None] - a_deg[None, :] + 180.0) % 360.0 - 180.0)
    nearest = np.argmin(diff, axis=1)
    return SkymaskTable(np.asarray(el)[nearest], np.asarray(dist)[nearest])


def _mask_edges(table: SkymaskTable, antenna_h_m: float) -> tuple[F64, np.ndarray]:
    """One horizontal edge per obstructed bin about the mask's place (0, 0): (n_edges, 6) east/north/up [m], and
    per bin the index of its edge (-1: open sky)."""
    n = table.n_az
    half = math.pi / n
    edges = []
    index = np.full(n, -1, dtype=np.int64)
    for k in range(n):
        el = float(table.el_deg[k])
        if el <= 0.0:
            continue
        a0, a1 = 2 * half * k, 2 * half * (k + 1)
        t = math.tan(math.radians(min(el, MAX_EL_DEG)))
        d = min(MASK_DIST_M, _MAX_EDGE_H_M / t)
        r = d / math.cos(half)  # the segment's middle, at the bin centre, is d away
        h = antenna_h_m + d * t
        index[k] = len(edges)
        edges.append([r * math.sin(a0), r * math.cos(a0), h, r * math.sin(a1), r * math.cos(a1), h])
    return np.asarray(edges, dtype=np.float64).reshape(-1, 6), index


def archive_from_skymask(table: SkymaskTable, lat_deg: float, lon_deg: float, path: str | Path, *,
                         extent_m: float = 60.0, spacing_m: float = 1.0, antenna_h_m: float = 1.5,
                         name: str = "skymask table") -> Path:
    """Write an archive covering ±``extent_m`` about (lat, lon) whose boundaries are the mask's (see the module).
    Returns ``path``."""
    from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
    from shadowmatch.core.match.candidates import bbox_about
    from shadowmatch.core.tiles.archive import ArchiveWriter
    from shadowmatch.core.tiles.edges import OPEN_SKY
    from shadowmatch.core.tiles.tileformat import TileBoundaries, encode_tile
    from shadowmatch.core.tiles.tiling import TileScheme

    edges0, bin_index = _mask_edges(table, antenna_h_m)
    bin_edge_row = np.where(bin_index >= 0, bin_index, OPEN_SKY).astype(np.int64)
    scheme = TileScheme.for_spacing(spacing_m, lat_deg, 32)
    bbox = bbox_about(lat_deg, lon_deg, extent_m)
    ids = scheme.tiles_for_bbox(*bbox, max_tiles=4096)
    if len(edges0):
        la1, lo1, h1 = enu_to_geodetic(edges0[:, 0], edges0[:, 1], edges0[:, 2], lat_deg, lon_deg, 0.0)
        la2, lo2, h2 = enu_to_geodetic(edges0[:, 3], edges0[:, 4], edges0[:, 5], lat_deg, lon_deg, 0.0)
    metadata = {
        "name": name, "attribution": "", "bounds": list(bbox), "zoom": scheme.zoom,
        "points_per_side": scheme.points_per_side, "grid_spacing_m": spacing_m, "n_az": table.n_az,
        "quantisation": {"coordinate_quantum_m": 0.001, "elevation_error_max_deg": 0.25,
                         "elevation_error_min_distance_m": 0.3},
        "format_version": 1, "model_sources": ["horizon mask table"], "model_crs": "local ENU",
        "height_datum": "unknown",
        "build_params": {"height_above_ground_m": antenna_h_m, "mask_lat_deg": lat_deg, "mask_lon_deg": lon_deg},
        "build_time": datetime.now(UTC).isoformat(),
        "build_id": f"skymask-{abs(hash((lat_deg, lon_deg, table.el_deg.tobytes()))) % 10**10}",
    }
    out = Path(path)
    with ArchiveWriter(out, metadata) as w:
        for tid in ids:
            lon_c, lat_c = scheme.tile_center(tid)
            px, py = scheme.point_enu(tid)
            if len(edges0):
                x1, y1, z1 = geodetic_to_enu(la1, lo1, h1, lat_c, lon_c, 0.0)
                x2, y2, z2 = geodetic_to_enu(la2, lo2, h2, lat_c, lon_c, 0.0)
                edges = np.stack([x1, y1, z1, x2, y2, z2], axis=1)
            else:
                edges = edges0
            bin_edge = np.broadcast_to(bin_edge_row, (len(px), table.n_az)).copy()  # the same mask everywhere
            tb = TileBoundaries.from_bin_edges(tid, scheme.points_per_side, antenna_h_m,
                                               np.ones(len(px), dtype=bool), np.zeros(len(px)), edges, bin_edge)
            w.add_tile(tid, encode_tile(tb, level=3))
    return out


def mask_place(lats_deg: list[float], lons_deg: list[float]) -> tuple[float, float, float]:
    """(lat, lon) of the mask (the median initial fix) and how far [m] the fixes spread from it (the largest)."""
    from shadowmatch.core.geodesy import geodetic_to_enu

    if not lats_deg:
        raise InputError("--skymask needs epochs with an initial fix (NMEA GGA, an Android Fix, or RINEX with "
                         "navigation for SPP): the mask's place is taken from them; or give --skymask-at LAT,LON")
    lat, lon = float(np.median(lats_deg)), float(np.median(lons_deg))
    e, n, _ = geodetic_to_enu(np.asarray(lats_deg), np.asarray(lons_deg), 0.0, lat, lon, 0.0)
    return lat, lon, float(np.max(np.hypot(e, n)))
