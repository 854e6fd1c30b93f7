"""Candidates: the outdoor grid points near a search origin, gathered across tile borders, and the
search areas that choose them.

Candidates are the outdoor grid points of the tiles that the search area touches, gathered into one
:class:`CandidateSet` in a local east/north frame about the search origin (the initial fix). Each tile
frame is ENU about its own centre; within a few hundred metres the frames differ by a rotation below
1e-5 rad, so positions are shifted, not rotated (error < 1 mm).

A search may be the union of several :class:`Region` s (the conventional fix's region and a filter's
prediction, however far apart), each optionally thinned to every k-th grid cell; a thinned cell stands for
k² cells (``CandidateSet.log_area``). With ``uncovered=True`` the grid cells of tiles that the archive does
not hold join the candidates as **uncovered** cells: places the receiver may be where the model says
nothing (outside the archive's coverage). They come after the covered candidates (``tile_of`` =
``len(skies)``, ``rows`` = −1) and have no boundary; the likelihood gives them an uninformed visibility.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import WGS84_A_M, WGS84_E2
from shadowmatch.core.match.street import StreetFrame
from shadowmatch.core.match.visibility import TileSky, azimuth_bins, tile_sky
from shadowmatch.core.tiles.archive import TileSource
from shadowmatch.core.tiles.tileformat import DecodedTile
from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = [
    "CandidateSet",
    "Region",
    "SearchArea",
    "bbox_about",
    "gather_candidates",
    "gather_regions",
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


@dataclass(frozen=True)
class Region:
    """One part of a search: ``area`` about (``lat_deg``, ``lon_deg``), keeping every ``thin``-th grid cell
    east and north (1: all)."""

    lat_deg: float
    lon_deg: float
    area: SearchArea
    thin: int = 1


@dataclass
class CandidateSet:
    """Candidates gathered from one or more tiles.

    ``east_m``, ``north_m`` (n,) float64 offsets from the origin [m]; ``h_m`` (n,) candidate height
    (ground + height above ground) in the model's datum [m]; ``tiles`` and their ``skies``
    (:class:`~shadowmatch.core.match.visibility.TileSky`), ``tile_of`` (n,) int64 index into them (sorted:
    candidates are grouped by tile) and ``rows`` (n,) int64 row in that tile's outdoor points; ``gx``, ``gy`` (n,) int64 global pixel (grid) coordinates of the archive's scheme.
    ``log_area`` (n,) the log of the number of grid cells each candidate stands for (0; log k² when thinned).
    Uncovered cells (see the module docstring) come last, with ``tile_of == len(skies)`` and ``rows == -1``.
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
    log_area: F64 | None = None
    uncovered: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if self.log_area is None:
            self.log_area = np.zeros(len(self.east_m))
        if self.uncovered is None:
            self.uncovered = np.asarray(self.tile_of >= len(self.skies))

    def __len__(self) -> int:
        return len(self.east_m)

    @property
    def n_covered(self) -> int:
        """How many candidates lie in tiles the archive holds (they come first)."""
        return len(self) - int(np.count_nonzero(self.uncovered_mask))

    @property
    def covered(self) -> NDArray[np.bool_]:
        """(n,) bool: the candidate lies in a tile the archive holds (it has a boundary)."""
        return ~self.uncovered_mask

    @property
    def area_log(self) -> F64:
        """``log_area`` as an array (never None)."""
        assert self.log_area is not None
        return self.log_area

    @property
    def n_az(self) -> int:
        return self.skies[0].n_az if self.skies else 360

    def tile_bounds(self) -> I64:
        """Start of each tile's run of candidates (candidates are grouped by tile): (n_tiles + 1,)."""
        return np.searchsorted(self.tile_of, np.arange(len(self.skies) + 1)).astype(np.int64)

    def boundary_at(self, sat_az_deg: F64, which: Literal["full", "reduced", "dist"] = "full") -> NDArray[np.float32]:
        """Boundary values (n_cand, n_sat) float32 at each satellite's azimuth bin: the boundary
        elevation, the reduced (diffraction) boundary [deg] or the edge distance [m] (NaN at uncovered
        cells)."""
        n, m = len(self), len(sat_az_deg)
        out = np.full((n, m), np.nan, dtype=np.float32)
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
        """``above_reduced``, ``above_full``: satellite-major (n_sat, n_cand) bool (see :mod:`visibility`);
        False at uncovered cells (which have no prediction: see :attr:`covered`)."""
        el = np.asarray(sat_el_deg, dtype=np.float32)
        n, m = len(self), len(el)
        nc = self.n_covered
        a_red = np.empty((m, n), dtype=bool)
        a_full = np.empty((m, n), dtype=bool)
        if nc < n:
            a_red[:, nc:] = False
            a_full[:, nc:] = False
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
            self.spacing_m, self.area_log[keep], self.uncovered_mask[keep],
        )

    @property
    def uncovered_mask(self) -> NDArray[np.bool_]:
        """``uncovered`` as an array (never None): (n,) bool, the cell lies in a tile the archive does not hold."""
        assert self.uncovered is not None
        return self.uncovered

    def detached(self) -> CandidateSet:
        """The same cells without their tiles (positions, cells, areas and coverage only), compact: what a
        smoother keeps of an epoch, so that kept epochs hold no decoded tile."""
        f32 = np.float32
        return CandidateSet(self.origin_lat_deg, self.origin_lon_deg, self.east_m.astype(f32),
                            self.north_m.astype(f32), self.h_m.astype(f32), self.uncovered_mask.astype(np.int8),
                            np.zeros(len(self), dtype=np.int8), self.gx.astype(np.int32), self.gy.astype(np.int32),
                            [], [], self.spacing_m, self.area_log.astype(f32), self.uncovered_mask.copy())

    def covered_only(self) -> CandidateSet:
        """The candidates in tiles the archive holds (``self`` when there are no others)."""
        nc = self.n_covered
        return self if nc == len(self) else self.subset(np.arange(nc))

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
    return gather_regions(tiles, lat_deg, lon_deg, [Region(lat_deg, lon_deg, area)],
                          diffraction_el_deg=diffraction_el_deg, diffraction_az_deg=diffraction_az_deg,
                          max_tiles=max_tiles, antenna_height_m=antenna_height_m)


def gather_regions(
    tiles: TileSource,
    lat_deg: float,
    lon_deg: float,
    regions: list[Region],
    *,
    diffraction_el_deg: float = 3.0,
    diffraction_az_deg: float = 3.0,
    max_tiles: int = 64,
    antenna_height_m: float | None = None,
    uncovered: bool = False,
    uncovered_thin: int = 2,
) -> CandidateSet:
    """The outdoor grid points inside the union of ``regions``, in the east/north frame about (lat, lon),
    from every tile the regions touch (each region keeps its own ``thin``-th cells; a cell in several regions
    appears once, at the finest thinning). With ``uncovered``, the cells of the touched tiles that the source
    does not hold follow as uncovered cells (height NaN: the caller knows no ground there), on every
    ``uncovered_thin``-th cell at least (their likelihood has no boundary to resolve). ``max_tiles`` bounds the
    tiles of each region."""
    for r in regions:
        a = r.area
        if not (math.isfinite(a.across_m) and math.isfinite(a.along_m) and a.across_m > 0 and a.along_m > 0):
            raise InputError(f"search area semi-axes must be positive, got {a.across_m}, {a.along_m} m")
        if not (isinstance(r.thin, int) and 1 <= r.thin <= 16):
            raise InputError(f"region thinning must be an integer in [1, 16], got {r.thin!r}")
    scheme = tiles.scheme
    ids: dict[TileId, None] = {}
    for r in regions:
        for tid in search_tiles(scheme, r.lat_deg, r.lon_deg, r.area.max_extent_m + 1.0, max_tiles=max_tiles):
            ids[tid] = None
    order = sorted(ids, key=lambda t: (t.y, t.x))
    parts: list[tuple[F64, F64, F64, I64, I64, I64, I64, F64]] = []
    holes: list[tuple[F64, F64, I64, I64, F64]] = []
    used: list[DecodedTile] = []
    skies: list[TileSky] = []
    npp = scheme.points_per_side
    spacing = 1.0
    for tid in order:
        t = tiles.get_decoded(tid)
        if t is None:
            if uncovered:
                te, tn = _grid_enu(scheme, tid)
                pi = np.arange(npp * npp, dtype=np.int64)
                coarse = [Region(r.lat_deg, r.lon_deg, r.area, max(r.thin, uncovered_thin)) for r in regions]
                sel, de, dn, la = _select(scheme, tid, te, tn, tid.x * npp + pi % npp, tid.y * npp + pi // npp,
                                          coarse, lat_deg, lon_deg)
                if len(sel):
                    holes.append((de, dn, tid.x * npp + sel % npp, tid.y * npp + sel // npp, la))
                    spacing = _tile_info(scheme, tid)[2]
            continue
        if len(t.point_index) == 0:
            continue
        pi_all = t.point_index
        inside, de, dn, la = _select(scheme, tid, t.east_m, t.north_m, tid.x * npp + pi_all % npp,
                                     tid.y * npp + pi_all // npp, regions, lat_deg, lon_deg)
        if len(inside) == 0:
            continue
        k = len(used)
        used.append(t)
        hag = t.boundaries.height_above_ground_m
        raise_m = 0.0 if antenna_height_m is None else float(antenna_height_m) - hag
        skies.append(tile_sky(t, diffraction_el_deg, diffraction_az_deg, raise_m))
        pi = pi_all[inside]
        parts.append((de, dn, t.ground_h_m[inside] + hag + raise_m, np.full(len(inside), k, dtype=np.int64),
                      inside.astype(np.int64), tid.x * npp + pi % npp, tid.y * npp + pi // npp, la))
        spacing = _tile_info(scheme, tid)[2]
    nk = len(used)
    for de, dn, gx, gy, la in holes:
        n = len(de)
        parts.append((de, dn, np.full(n, np.nan), np.full(n, nk, dtype=np.int64), np.full(n, -1, dtype=np.int64),
                      gx, gy, la))
    if not parts:
        z = np.zeros(0, dtype=np.float64)
        zi = np.zeros(0, dtype=np.int64)
        return CandidateSet(lat_deg, lon_deg, z, z, z, zi, zi, zi, zi, [], [], spacing, z)
    def f64(i: int) -> F64:
        return np.concatenate([np.asarray(p[i], dtype=np.float64) for p in parts])

    def i64(i: int) -> I64:
        return np.concatenate([np.asarray(p[i], dtype=np.int64) for p in parts])

    return CandidateSet(lat_deg, lon_deg, f64(0), f64(1), f64(2), i64(3), i64(4), i64(5), i64(6), used, skies,
                        spacing, f64(7))


def _select(scheme: TileScheme, tid: TileId, te: F64, tn: F64, gx: I64, gy: I64, regions: list[Region],
            lat_deg: float, lon_deg: float) -> tuple[I64, F64, F64, F64]:
    """Of a tile's points at tile-frame (te, tn) [m] with global cells (gx, gy): the indices inside the union
    of the regions, their (east, north) offsets [m] from (lat, lon), and the log of the cells each stands for."""
    e0, n0 = _origin_in_tile(scheme, tid, lat_deg, lon_deg)
    keep = np.zeros(len(te), dtype=bool)
    thin_of = np.full(len(te), 1 << 30, dtype=np.int64)
    for r in regions:
        er, nr = (e0, n0) if (r.lat_deg, r.lon_deg) == (lat_deg, lon_deg) else _origin_in_tile(
            scheme, tid, r.lat_deg, r.lon_deg)
        inside = r.area.contains(te - er, tn - nr)
        if r.thin > 1:
            inside &= (gx % r.thin == 0) & (gy % r.thin == 0)
        keep |= inside
        thin_of = np.where(inside, np.minimum(thin_of, r.thin), thin_of)
    sel = np.flatnonzero(keep)
    return sel, te[sel] - e0, tn[sel] - n0, 2.0 * np.log(thin_of[sel].astype(np.float64))


_GRID_CACHE: dict[tuple[int, int, int, int], tuple[F64, F64]] = {}


def _grid_enu(scheme: TileScheme, tid: TileId) -> tuple[F64, F64]:
    """Tile-frame (east, north) [m] of all of a tile's grid points (cached: uncovered tiles recur epoch after
    epoch)."""
    key = (scheme.zoom, scheme.points_per_side, tid.x, tid.y)
    hit = _GRID_CACHE.get(key)
    if hit is None:
        hit = scheme.point_enu(tid)
        if len(_GRID_CACHE) > 256:
            _GRID_CACHE.clear()
        _GRID_CACHE[key] = hit
    return hit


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
