"""Small box-building archives made with the core's reference kernel, for tests, demos and benchmarks.

:func:`build_box_archive` lays the archive's grid over an area, drops the points inside boxes, and
computes every outdoor point's boundary with :func:`shadowmatch.core.tiles.edges.brute_force_bin_edges`
against the boxes' roof edges (exact for flat-roofed prisms), then writes a PMTiles archive with the
core's tile codec. It needs no worker dependencies; for real models use the worker's build.

:func:`street_canyon` gives the boxes of a straight street between two rows of buildings.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.candidates import bbox_about
from shadowmatch.core.tiles.archive import ArchiveWriter
from shadowmatch.core.tiles.edges import brute_force_bin_edges
from shadowmatch.core.tiles.tileformat import TileBoundaries, encode_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = ["Box", "Street", "build_box_archive", "street_canyon"]



@dataclass(frozen=True)
class Box:
    """A flat-roofed building: a rectangle rotated by ``azimuth_deg`` about its centre (east_m, north_m)
    [m] in the area's ENU frame, ``length_m`` along the azimuth, ``width_m`` across, roof ``height_m``
    above the ground (ground at height 0)."""

    east_m: float
    north_m: float
    length_m: float
    width_m: float
    height_m: float
    azimuth_deg: float = 0.0

    def corners(self) -> F64:
        """(4, 2) east/north corners [m], counter-clockwise."""
        th = math.radians(self.azimuth_deg)
        ua = np.array([math.sin(th), math.cos(th)])
        uc = np.array([ua[1], -ua[0]])
        c = np.array([self.east_m, self.north_m])
        hl, hw = self.length_m / 2, self.width_m / 2
        return np.array([c - hl * ua - hw * uc, c + hl * ua - hw * uc, c + hl * ua + hw * uc, c - hl * ua + hw * uc])


@dataclass(frozen=True)
class Street:
    """A straight street: centre line through (east_m, north_m) at ``azimuth_deg``, ``length_m`` long,
    ``width_m`` between the facades; footpaths run ``footpath_offset_m`` from each facade."""

    east_m: float
    north_m: float
    azimuth_deg: float
    length_m: float
    width_m: float
    footpath_offset_m: float = 1.5



def street_canyon(
    width_m: float = 20.0,
    length_m: float = 120.0,
    heights_m: Sequence[float] = (25.0, 40.0, 18.0, 30.0, 22.0, 35.0),
    depth_m: float = 30.0,
    azimuth_deg: float = 0.0,
    gap_m: float = 4.0,
) -> tuple[list[Box], Street]:
    """Boxes on both sides of a straight street through the origin, and the street itself.

    ``heights_m`` cycles over the blocks (alternating sides), so the two facades differ: the
    asymmetry is what lets shadow matching tell the footpaths apart.
    """
    if width_m <= 2 or length_m <= 10 or depth_m <= 1:
        raise InputError("street width > 2 m, length > 10 m and building depth > 1 m please")
    th = math.radians(azimuth_deg)
    ua = np.array([math.sin(th), math.cos(th)])
    uc = np.array([ua[1], -ua[0]])
    n_blocks = 3
    block = (length_m - (n_blocks - 1) * gap_m) / n_blocks
    boxes: list[Box] = []
    k = 0
    for side in (-1, 1):
        for b in range(n_blocks):
            s = -length_m / 2 + block / 2 + b * (block + gap_m)
            c = s * ua + side * (width_m / 2 + depth_m / 2) * uc
            boxes.append(Box(float(c[0]), float(c[1]), block, depth_m, float(heights_m[k % len(heights_m)]), azimuth_deg))
            k += 1
    return boxes, Street(0.0, 0.0, azimuth_deg, length_m, width_m)


def _inside(px: F64, py: F64, corners: F64) -> NDArray[np.bool_]:
    pos = np.ones(len(px), dtype=bool)
    neg = np.ones(len(px), dtype=bool)
    for i in range(4):
        a, b = corners[i], corners[(i + 1) % 4]
        cross = (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])
        pos &= cross >= 0.0
        neg &= cross <= 0.0
    return pos | neg


def build_box_archive(
    path: str | Path,
    origin_lat_deg: float,
    origin_lon_deg: float,
    boxes: Sequence[Box],
    *,
    extent_m: float = 60.0,
    spacing_m: float = 1.0,
    points_per_side: int = 32,
    n_az: int = 360,
    height_above_ground_m: float = 1.5,
    name: str = "toy",
) -> Path:
    """Write an archive of the boxes covering ±``extent_m`` about the origin; returns its path.

    Every tile that the square touches is written (tiles with no outdoor point are skipped).
    """
    scheme = TileScheme.for_spacing(spacing_m, origin_lat_deg, points_per_side)
    bbox = bbox_about(origin_lat_deg, origin_lon_deg, extent_m)
    ids = scheme.tiles_for_bbox(*bbox, max_tiles=4096)
    # boxes' roof edges and footprints in lon/lat, re-projected into each tile's frame
    geo = []
    for bx in boxes:
        cr = bx.corners()
        lat, lon, _ = enu_to_geodetic(cr[:, 0], cr[:, 1], 0.0, origin_lat_deg, origin_lon_deg, 0.0)
        geo.append((lat, lon, bx.height_m))
    meta_bounds = list(bbox)
    metadata = {
        "name": name,
        "attribution": "synthetic boxes (shadowmatch test fixtures)",
        "bounds": meta_bounds,
        "zoom": scheme.zoom,
        "points_per_side": scheme.points_per_side,
        "grid_spacing_m": spacing_m,
        "n_az": n_az,
        "quantisation": {"coordinate_quantum_m": 0.001, "elevation_error_max_deg": 0.25,
                         "elevation_error_min_distance_m": 0.3},
        "format_version": 1,
        "model_sources": ["toyworld boxes"],
        "model_crs": "local ENU",
        "height_datum": "ellipsoidal",
        "build_params": {"height_above_ground_m": height_above_ground_m, "n_boxes": len(boxes)},
        "build_time": datetime.now(UTC).isoformat(),
        "build_id": "toy-" + str(abs(hash((origin_lat_deg, origin_lon_deg, len(boxes)))) % 10**8),
    }
    out = Path(path)
    n_tiles = 0
    with ArchiveWriter(out, metadata) as w:
        for tid in ids:
            payload = _tile_payload(scheme, tid, geo, n_az, height_above_ground_m)
            if payload is not None:
                w.add_tile(tid, payload)
                n_tiles += 1
    if n_tiles == 0:
        raise InputError("no outdoor points in the area: nothing to write")
    return out


def _tile_payload(
    scheme: TileScheme, tid: TileId, geo: list[tuple[F64, F64, float]], n_az: int, hag_m: float
) -> bytes | None:
    lon_c, lat_c = scheme.tile_center(tid)
    px, py = scheme.point_enu(tid)
    outdoor = np.ones(len(px), dtype=bool)
    edges = []
    for lat, lon, h in geo:
        e, n, _ = geodetic_to_enu(lat, lon, 0.0, lat_c, lon_c, 0.0)
        cr = np.stack([e, n], axis=1)
        outdoor &= ~_inside(px, py, cr)
        for i in range(4):
            a, b = cr[i], cr[(i + 1) % 4]
            edges.append([a[0], a[1], h, b[0], b[1], h])
    if not outdoor.any():
        return None
    edges_m = np.asarray(edges, dtype=np.float64).reshape(-1, 6)
    ox, oy = px[outdoor], py[outdoor]
    oz = np.full(len(ox), hag_m)
    bin_edge, _, _ = brute_force_bin_edges(ox, oy, oz, edges_m, n_az)
    tb = TileBoundaries.from_bin_edges(
        tid, scheme.points_per_side, hag_m, outdoor, np.zeros(len(ox)), edges_m, bin_edge
    )
    return encode_tile(tb, level=3)


def describe(path: str | Path) -> str:  # pragma: no cover - convenience for the CLI
    """One-line JSON summary of an archive's metadata."""
    from shadowmatch.core.tiles.archive import ArchiveReader

    with ArchiveReader(path) as r:
        return json.dumps({"tiles": len(r), "zoom": r.scheme.zoom, "n": r.scheme.points_per_side})
