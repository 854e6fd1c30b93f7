"""Terrain, grid and indoor test: which tiles a model covers and which of their points are outdoors.

Frames (see also :mod:`shadowmatch.worker.skymask`):

- the **model frame** (:class:`~shadowmatch.worker.model.CityModel`): east/north [m] of the
  tangent-plane projection about the model origin (``geodetic_to_enu`` at height 0) and the height in
  the model's vertical datum as the third axis (what the loaders produce);
- a **tile frame** (:mod:`shadowmatch.core.tiles.tiling`): ENU [m] about the tile centre at height 0.

:func:`model_to_ecef` maps model coordinates exactly to ECEF (through geodetic lat/lon and the
datum height taken as the ellipsoidal height: the geometry is what matters, a constant datum offset
changes no azimuth and no elevation measurably); tiles then take ECEF to their own ENU. Grid points
go the other way (:func:`tile_points_in_model`) for the terrain and the indoor test.

Grid points: the tile scheme's pixel centres (``TileScheme.point_enu``), ``height_m`` above the
terrain. Tiles: those of the tile scheme that lie within ``margin_m`` of a building footprint,
optionally restricted to a lon/lat ``bbox`` (whole tiles: every tile that intersects it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64, I64, Bool
from shadowmatch.core.errors import InputError, ModelError
from shadowmatch.core.geodesy import (
    WGS84_A_M,
    WGS84_E2,
    ecef_to_enu,
    enu_rotation,
    enu_to_geodetic,
    geodetic_to_ecef,
    geodetic_to_enu,
)
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = [
    "Footprints",
    "TilePoints",
    "model_to_ecef",
    "plan_tiles",
    "tile_affine",
    "tile_edges",
    "tile_points",
    "tile_points_in_model",
]



def _radius_m(lat_deg: float) -> float:
    """Gaussian mean radius of curvature at ``lat_deg`` [m]."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A_M * math.sqrt(1.0 - WGS84_E2) / w


def model_to_ecef(e_m: F64, n_m: F64, h_m: F64, lat0_deg: float, lon0_deg: float) -> tuple[F64, F64, F64]:
    """Model-frame points (tangent-plane east/north [m] at height 0, datum height [m]) to ECEF [m].

    Recovers the ellipsoid point whose tangent-plane coordinates are (e, n): its "up" is about
    −(e² + n²)/(2R); one correction step makes the recovered height zero to well under a
    millimetre at 10 km from the origin.
    """
    e = np.asarray(e_m, dtype=np.float64)
    n = np.asarray(n_m, dtype=np.float64)
    u = -(e * e + n * n) / (2.0 * _radius_m(lat0_deg))
    lat, lon, h = enu_to_geodetic(e, n, u, lat0_deg, lon0_deg, 0.0)
    lat, lon, _ = enu_to_geodetic(e, n, u - h, lat0_deg, lon0_deg, 0.0)
    return geodetic_to_ecef(lat, lon, np.asarray(h_m, dtype=np.float64))


def tile_points_in_model(
    scheme: TileScheme, tile: TileId, lat0_deg: float, lon0_deg: float
) -> tuple[F64, F64, F64, F64]:
    """The tile's grid points: tile-frame (east, north) and model-frame (east, north) [m], each (N*N,)."""
    lon, lat, te, tn = scheme.point_positions(tile)
    me, mn, _ = geodetic_to_enu(lat, lon, 0.0, lat0_deg, lon0_deg, 0.0)
    return te, tn, me, mn


def ecef_to_tile(x: F64, y: F64, z: F64, scheme: TileScheme, tile: TileId) -> tuple[F64, F64, F64]:
    """ECEF [m] to the tile frame [m]."""
    lon_c, lat_c = scheme.tile_center(tile)
    return ecef_to_enu(x, y, z, lat_c, lon_c, 0.0)


def ecef_rotation_to_tile(scheme: TileScheme, tile: TileId) -> F64:
    """(3, 3) rotation taking ECEF vectors to tile-frame vectors (rows: east, north, up)."""
    lon_c, lat_c = scheme.tile_center(tile)
    return enu_rotation(lat_c, lon_c)


def model_rotation_to_ecef(lat0_deg: float, lon0_deg: float) -> F64:
    """(3, 3) rotation taking model-frame vectors (east, north, up at the origin) to ECEF."""
    return enu_rotation(lat0_deg, lon0_deg).T


# --------------------------------------------------------------------------------------------------
# Footprints and the indoor test
# --------------------------------------------------------------------------------------------------


class Footprints:
    """The model's building footprints in the model frame, with an STRtree for tile queries."""

    def __init__(self, model: Any) -> None:
        import shapely

        geoms = np.empty(len(model.buildings), dtype=object)
        geoms[:] = [b.footprint for b in model.buildings]
        geoms = geoms[~shapely.is_missing(geoms)]
        geoms = geoms[~shapely.is_empty(geoms)]
        bad = ~shapely.is_valid(geoms)
        if bad.any():
            geoms[bad] = shapely.make_valid(geoms[bad])
        self.geoms = geoms
        self.tree = shapely.STRtree(self.geoms)

    def __len__(self) -> int:
        return len(self.geoms)

    def near(self, geom: Any, distance_m: float) -> I64:
        """Indices of footprints within ``distance_m`` of ``geom``."""
        return np.asarray(self.tree.query(geom, predicate="dwithin", distance=distance_m), dtype=np.int64)

    def indoor(self, e_m: F64, n_m: F64) -> Bool:
        """True where a model-frame point lies inside a footprint (boundary counts as outdoor)."""
        import shapely

        out = np.zeros(len(e_m), dtype=bool)
        if len(e_m) == 0 or len(self.geoms) == 0:
            return out
        box = shapely.box(float(e_m.min()), float(n_m.min()), float(e_m.max()), float(n_m.max()))
        idx = self.tree.query(box, predicate="intersects")
        if len(idx) == 0:
            return out
        union = shapely.union_all(self.geoms[idx])
        shapely.prepare(union)
        return np.asarray(shapely.contains_xy(union, e_m, n_m), dtype=bool)


# --------------------------------------------------------------------------------------------------
# Tiles
# --------------------------------------------------------------------------------------------------


def _tile_polygon_model(scheme: TileScheme, tile: TileId, lat0: float, lon0: float) -> Any:
    import shapely

    lo0, la0, lo1, la1 = scheme.tile_bounds(tile)
    lons = np.array([lo0, lo1, lo1, lo0])
    lats = np.array([la0, la0, la1, la1])
    e, n, _ = geodetic_to_enu(lats, lons, 0.0, lat0, lon0, 0.0)
    return shapely.Polygon(np.column_stack([e, n]))


def plan_tiles(
    model: Any,
    spacing_m: float = 1.0,
    *,
    margin_m: float = 20.0,
    bbox: tuple[float, float, float, float] | None = None,
    footprints: Footprints | None = None,
    target_points: int = 64,
) -> tuple[TileScheme, list[TileId]]:
    """The tile scheme for ``spacing_m`` [m] and the tiles to build, sorted by (y, x).

    A tile is built when a footprint lies within ``margin_m`` [m] of it; with ``bbox``
    (min_lon, min_lat, max_lon, max_lat) [deg] only tiles intersecting it.
    """
    if not (math.isfinite(margin_m) and margin_m >= 0):
        raise InputError(f"margin_m must be >= 0, got {margin_m!r}")
    lat0, lon0 = float(model.origin_lat_deg), float(model.origin_lon_deg)
    scheme = TileScheme.for_spacing(spacing_m, lat0, target_points)
    fps = footprints if footprints is not None else Footprints(model)
    if len(fps) == 0:
        raise ModelError("the model has no building footprints: nothing to build")
    import shapely

    b = shapely.total_bounds(fps.geoms)
    pad = margin_m + 1.0
    ce = np.array([b[0] - pad, b[2] + pad, b[2] + pad, b[0] - pad])
    cn = np.array([b[1] - pad, b[1] - pad, b[3] + pad, b[3] + pad])
    lat, lon, _ = enu_to_geodetic(ce, cn, np.zeros(4), lat0, lon0, 0.0)
    min_lon, max_lon = float(lon.min()), float(lon.max())
    min_lat, max_lat = float(lat.min()), float(lat.max())
    if bbox is not None:
        min_lon, min_lat = max(min_lon, bbox[0]), max(min_lat, bbox[1])
        max_lon, max_lat = min(max_lon, bbox[2]), min(max_lat, bbox[3])
        if min_lon > max_lon or min_lat > max_lat:
            raise InputError(f"bbox {bbox} does not overlap the model (lon {lon.min():.5f}..{lon.max():.5f}, "
                             f"lat {lat.min():.5f}..{lat.max():.5f})")
    cands = scheme.tiles_for_bbox(min_lon, min_lat, max_lon, max_lat, max_tiles=2_000_000)
    keep = [t for t in cands if len(fps.near(_tile_polygon_model(scheme, t, lat0, lon0), margin_m))]
    return scheme, sorted(keep, key=lambda t: (t.y, t.x))


@dataclass(frozen=True, eq=False)
class TilePoints:
    """A tile's candidate points. All arrays (N*N,) row-major from the NW corner:
    ``east_m``, ``north_m`` tile frame [m]; ``ground_h_m`` terrain height [m, model datum];
    ``outdoor`` bool; ``z_m`` = ground + height above ground [m] (tile-frame height)."""

    tile: TileId
    east_m: F64
    north_m: F64
    ground_h_m: F64
    outdoor: Bool
    height_m: float

    @property
    def z_m(self) -> F64:
        return self.ground_h_m + self.height_m


def tile_points(
    model: Any, scheme: TileScheme, tile: TileId, *, height_m: float = 1.5, footprints: Footprints | None = None
) -> TilePoints:
    """Candidate points of one tile: positions, terrain height and the outdoor mask."""
    if not (math.isfinite(height_m) and 0.0 <= height_m <= 1000.0):
        raise InputError(f"height above ground must be in [0, 1000] m, got {height_m!r}")
    lat0, lon0 = float(model.origin_lat_deg), float(model.origin_lon_deg)
    te, tn, me, mn = tile_points_in_model(scheme, tile, lat0, lon0)
    fps = footprints if footprints is not None else Footprints(model)
    outdoor = ~fps.indoor(me, mn)
    ground = np.asarray(model.terrain.height_at(me, mn), dtype=np.float64)
    if not np.all(np.isfinite(ground[outdoor])):
        bad = int((~np.isfinite(ground[outdoor])).sum())
        raise ModelError(f"tile {tile}: terrain height is not finite at {bad} outdoor points")
    ground = np.where(np.isfinite(ground), ground, 0.0)
    return TilePoints(tile, te, tn, ground, outdoor, float(height_m))


# --------------------------------------------------------------------------------------------------
# Edges between frames
# --------------------------------------------------------------------------------------------------


def edges_to_ecef(edges: Any, lat0_deg: float, lon0_deg: float) -> Any:
    """A model-frame :class:`~shadowmatch.worker.edgesets.EdgeSet` in ECEF [m] (endpoints exact through
    :func:`model_to_ecef`; the silhouette normals rotated with the origin's axes)."""
    from shadowmatch.worker.edgesets import EdgeSet

    e = edges.edges_m
    ax, ay, az = model_to_ecef(e[:, 0], e[:, 1], e[:, 2], lat0_deg, lon0_deg)
    bx, by, bz = model_to_ecef(e[:, 3], e[:, 4], e[:, 5], lat0_deg, lon0_deg)
    r = model_rotation_to_ecef(lat0_deg, lon0_deg)
    return EdgeSet(np.column_stack([ax, ay, az, bx, by, bz]), edges.n1 @ r.T, edges.n2 @ r.T, edges.always)


def tile_affine(scheme: TileScheme, tile: TileId) -> F64:
    """(3, 4) [R | t]: the rigid motion taking ECEF [m] to the tile frame [m]."""
    lon_c, lat_c = scheme.tile_center(tile)
    r = ecef_rotation_to_tile(scheme, tile)
    ox, oy, oz = geodetic_to_ecef(lat_c, lon_c, 0.0)
    t = -r @ np.array([float(ox), float(oy), float(oz)])
    return np.column_stack([r, t])


def edges_to_tile(edges_ecef: Any, scheme: TileScheme, tile: TileId) -> Any:
    """An ECEF edge set in the tile frame [m] (an exact rigid motion)."""
    return edges_ecef.transformed(tile_affine(scheme, tile))


def tile_edges(edges_ecef: Any, scheme: TileScheme, tile: TileId, px_m: F64, py_m: F64, pz_m: F64) -> Any:
    """The ECEF edges that may be seen from the points (tile frame [m]), in the tile frame: the transform and
    the exact tile cull in one compiled pass (:func:`shadowmatch.worker.skymask.tile_candidates`)."""
    from shadowmatch.worker.skymask import tile_candidates

    return tile_candidates(px_m, py_m, pz_m, edges_ecef, tile_affine(scheme, tile))
