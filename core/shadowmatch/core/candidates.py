"""Candidates: the outdoor grid points near a search origin, gathered across tile borders, and the
search areas that choose them.

Candidates are the outdoor grid points of the tiles that the search area touches, gathered into one
:class:`CandidateSet` in a local east/north frame about the search origin (the initial fix). Each tile
frame is ENU about its own centre; within a few hundred metres the frames differ by a rotation below
1e-5 rad, so positions are shifted, not rotated (error < 1 mm).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.archive import TileSource
from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import WGS84_A_M, WGS84_E2
from shadowmatch.core.street import StreetFrame
from shadowmatch.core.tileformat import DecodedTile
from shadowmatch.core.tiles import TileId, TileScheme
from shadowmatch.core.visibility import TileSky, azimuth_bins, tile_sky

__all__ = [
    "CandidateSet",
    "SearchArea",
    "bbox_about",
    "gather_candidates",
    "search_tiles",
]


@dataclass(frozen=True)
class SearchArea:
    """A search area about the origin: an ellipse with semi-axes ``across_m`` (across the street,
    perpendicular to ``street_azimuth_deg``) and ``along_m`` (along it). A circle when both are equal
    (then the azimuth does not matter)."""

    across_m: float
    along_m: float
    street_azimuth_deg: float = 0.0

    @classmethod
    def circle(cls, radius_m: float) -> SearchArea:
        return cls(radius_m, radius_m, 0.0)

    @property
    def max_extent_m(self) -> float:
        return max(self.across_m, self.along_m)

    def contains(self, east_m: F64, north_m: F64) -> NDArray[np.bool_]:
        """Which (east, north) offsets [m] from the origin lie inside (shapes broadcast)."""
        along, across = StreetFrame(self.street_azimuth_deg).to_along_across(east_m, north_m)
        return np.asarray((along / self.along_m) ** 2 + (across / self.across_m) ** 2 <= 1.0)


@dataclass
class CandidateSet:
    """Candidates gathered from one or more tiles.

    ``east_m``, ``north_m`` (n,) float64 offsets from the origin [m]; ``h_m`` (n,) candidate height
    (ground + height above ground) in the model's datum [m]; ``tiles`` and their ``skies``
    (:class:`~shadowmatch.core.visibility.TileSky`), ``tile_of`` (n,) int64 index into them (sorted:
    candidates are grouped by tile) and ``rows`` (n,) int64 row in that tile's outdoor points; ``gx``, ``gy`` (n,) int64 global pixel (grid) coordinates of the archive's scheme.
    """

    origin_lat_deg: float
    origin_lon_deg: float
    east_m: F64
    north_m: F64
    h_m: F64
    tile_of: I64
    rows: I64
    gx: I64
    gy: I64
    tiles: list[DecodedTile] = field(default_factory=list)
    skies: list[TileSky] = field(default_factory=list)
    spacing_m: float = 1.0

    def __len__(self) -> int:
        return len(self.east_m)

    @property
    def n_az(self) -> int:
        return self.skies[0].n_az if self.skies else 360

    def tile_bounds(self) -> I64:
        """Start of each tile's run of candidates (candidates are grouped by tile): (n_tiles + 1,)."""
        return np.searchsorted(self.tile_of, np.arange(len(self.skies) + 1)).astype(np.int64)

    def boundary_at(self, sat_az_deg: F64, which: Literal["full", "reduced", "dist"] = "full") -> NDArray[np.float32]:
        """Boundary values (n_cand, n_sat) float32 at each satellite's azimuth bin: the boundary
        elevation, the reduced (diffraction) boundary [deg] or the edge distance [m]."""
        n, m = len(self), len(sat_az_deg)
        out = np.empty((n, m), dtype=np.float32)
        bins = azimuth_bins(np.asarray(sat_az_deg, dtype=np.float64), self.n_az)
        tb = self.tile_bounds()
        for k, sky in enumerate(self.skies):
            lo, hi = int(tb[k]), int(tb[k + 1])
            rows = self.rows[lo:hi]
            if which == "dist":
                out[lo:hi] = np.asarray(self.tiles[k].dist_m, dtype=np.float32)[rows[:, None], bins[None, :]]
            else:
                f, r = sky.gather(bins, rows)
                out[lo:hi] = (f if which == "full" else r).T
        return out

    def masks(self, sat_az_deg: F64, sat_el_deg: F64) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """``above_reduced``, ``above_full``: satellite-major (n_sat, n_cand) bool (see :mod:`visibility`)."""
        el = np.asarray(sat_el_deg, dtype=np.float32)
        n, m = len(self), len(el)
        a_red = np.empty((m, n), dtype=bool)
        a_full = np.empty((m, n), dtype=bool)
        bins = azimuth_bins(np.asarray(sat_az_deg, dtype=np.float64), self.n_az)
        elc = el[:, None]
        tb = self.tile_bounds()
        for k, sky in enumerate(self.skies):
            lo, hi = int(tb[k]), int(tb[k + 1])
            if hi == lo:
                continue
            f, r = sky.gather(bins, self.rows[lo:hi])
            np.greater(elc, f, out=a_full[:, lo:hi])
            np.greater(elc, r, out=a_red[:, lo:hi])
        up = el > 0.0
        if not np.all(up):
            a_full &= up[:, None]
            a_red &= up[:, None]
        return a_red, a_full

    def subset(self, keep: NDArray[np.bool_] | I64) -> CandidateSet:
        """The candidates selected by a mask or index array (tiles are shared, not copied)."""
        return CandidateSet(
            self.origin_lat_deg, self.origin_lon_deg, self.east_m[keep], self.north_m[keep], self.h_m[keep],
            self.tile_of[keep], self.rows[keep], self.gx[keep], self.gy[keep], self.tiles, self.skies,
            self.spacing_m,
        )

    def nearest(self, east_m: float, north_m: float) -> int:
        """Index of the candidate nearest to an (east, north) offset [m]; −1 if there are none."""
        if len(self) == 0:
            return -1
        d2 = (self.east_m - east_m) ** 2 + (self.north_m - north_m) ** 2
        return int(np.argmin(d2))


def bbox_about(lat_deg: float, lon_deg: float, half_m: float) -> tuple[float, float, float, float]:
    """The box of ±``half_m`` [m] about (lat, lon) [deg] as (west, south, east, north) [deg]: a rough
    metres-to-degrees conversion (111,320 m per degree of latitude, × cos(lat) for longitude; longitudes
    clamped to [-180, 180]). Callers add a metre or two of margin where exact coverage matters."""
    dlat = half_m / 111_320.0
    dlon = half_m / (111_320.0 * max(0.01, math.cos(math.radians(lat_deg))))
    return max(-180.0, lon_deg - dlon), lat_deg - dlat, min(180.0, lon_deg + dlon), lat_deg + dlat


def search_tiles(
    scheme: TileScheme, lat_deg: float, lon_deg: float, reach_m: float, *, max_tiles: int | None = None
) -> list[TileId]:
    """The tiles a search reaching ``reach_m`` [m] from (lat, lon) [deg] reads, sorted by (y, x): those
    the box of ±``reach_m`` about the point touches (:func:`bbox_about`). What :func:`gather_candidates`
    reads, and what a client must have cached to match offline."""
    return scheme.tiles_for_bbox(*bbox_about(lat_deg, lon_deg, reach_m), max_tiles=max_tiles)


def gather_candidates(
    tiles: TileSource,
    lat_deg: float,
    lon_deg: float,
    area: SearchArea,
    *,
    diffraction_el_deg: float = 3.0,
    diffraction_az_deg: float = 3.0,
    max_tiles: int = 64,
    antenna_height_m: float | None = None,
) -> CandidateSet:
    """The outdoor grid points inside ``area`` about (lat, lon), from every tile the area touches.

    Tiles missing from the source are skipped (their points are simply not candidates).
    ``antenna_height_m``: height above ground to evaluate boundaries and candidate heights at (default:
    the archive's grid height).
    """
    if not (math.isfinite(area.across_m) and math.isfinite(area.along_m) and area.across_m > 0 and area.along_m > 0):
        raise InputError(f"search area semi-axes must be positive, got {area.across_m}, {area.along_m} m")
    scheme = tiles.scheme
    ids = search_tiles(scheme, lat_deg, lon_deg, area.max_extent_m + 1.0, max_tiles=max_tiles)
    es: list[F64] = []
    ns: list[F64] = []
    hs: list[F64] = []
    tof: list[I64] = []
    rws: list[I64] = []
    gxs: list[I64] = []
    gys: list[I64] = []
    used: list[DecodedTile] = []
    skies: list[TileSky] = []
    npp = scheme.points_per_side
    spacing = 1.0
    for tid in ids:
        t = tiles.get_decoded(tid)
        if t is None or len(t.point_index) == 0:
            continue
        e0, n0 = _origin_in_tile(scheme, tid, lat_deg, lon_deg)
        de = t.east_m - e0
        dn = t.north_m - n0
        inside = np.flatnonzero(area.contains(de, dn))
        if len(inside) == 0:
            continue
        k = len(used)
        used.append(t)
        hag = t.boundaries.height_above_ground_m
        raise_m = 0.0 if antenna_height_m is None else float(antenna_height_m) - hag
        skies.append(tile_sky(t, diffraction_el_deg, diffraction_az_deg, raise_m))
        es.append(de[inside])
        ns.append(dn[inside])
        hs.append(t.ground_h_m[inside] + hag + raise_m)
        tof.append(np.full(len(inside), k, dtype=np.int64))
        rws.append(inside.astype(np.int64))
        pi = t.point_index[inside]
        gxs.append(tid.x * npp + pi % npp)
        gys.append(tid.y * npp + pi // npp)
        spacing = _tile_info(scheme, tid)[2]
    if not used:
        z = np.zeros(0, dtype=np.float64)
        zi = np.zeros(0, dtype=np.int64)
        return CandidateSet(lat_deg, lon_deg, z, z, z, zi, zi, zi, zi, [], [], spacing)
    return CandidateSet(
        lat_deg, lon_deg, np.concatenate(es), np.concatenate(ns), np.concatenate(hs), np.concatenate(tof),
        np.concatenate(rws), np.concatenate(gxs), np.concatenate(gys), used, skies, spacing,
    )


_TILE_CACHE: dict[tuple[int, int, int, int], tuple[float, float, float]] = {}


def _tile_info(scheme: TileScheme, tid: TileId) -> tuple[float, float, float]:
    """(lon_c, lat_c, mean spacing [m]) of a tile, cached."""
    key = (scheme.zoom, scheme.points_per_side, tid.x, tid.y)
    hit = _TILE_CACHE.get(key)
    if hit is None:
        lon, lat = scheme.tile_center(tid)
        se, sn = scheme.spacing_m(tid)
        hit = (lon, lat, 0.5 * (se + sn))
        if len(_TILE_CACHE) > 4096:
            _TILE_CACHE.clear()
        _TILE_CACHE[key] = hit
    return hit


def _origin_in_tile(scheme: TileScheme, tid: TileId, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """(east, north) [m] of (lat, lon) in the tile's frame: a local expansion with the ellipsoid's
    radii of curvature at the tile centre (error below 2 mm within 150 m of the centre)."""
    lon_c, lat_c, _ = _tile_info(scheme, tid)
    phi = math.radians(lat_c)
    s2 = math.sin(phi) ** 2
    n_rad = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
    m_rad = n_rad * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2)
    dphi = math.radians(lat_deg - lat_c)
    dlam = math.radians(lon_deg - lon_c)
    phi_m = phi + 0.5 * dphi
    return dlam * n_rad * math.cos(phi_m), dphi * m_rad
