"""Footprints with heights as columns: the vectorised path of the loaders that read many flat polygons
(vector tiles, GeoParquet, FlatGeobuf, GeoPackage, shapefiles).

A reader fills a :class:`PrismTable`: one shapely Polygon/MultiPolygon per feature (an object array, in
the file's CRS), its height above the ground and its base above the ground [m], and an id. The table
rides on its :class:`~shadowmatch.worker.loaders.common.RawFile` (``RawFile.prisms``) through the
conversion to the local frame (one ``shapely.transform`` call per file) and becomes
:class:`~shadowmatch.worker.model.Building` prisms in :func:`table_buildings`, with shapely 2 array
functions and numpy throughout: validity and repair, area and extent checks, the terrain under each
footprint, the heights and their plausibility. No step loops over the features in Python except the
creation of the ``Building`` objects themselves (no geometry work).

Heights (:func:`heights_from_columns`): the first column present, per feature, of :data:`HEIGHT_KEYS`
(``height``, ``render_height``, ``measuredHeight``, ``building:height``, ``z``), else a level count
(:data:`LEVEL_KEYS`) × the storey height; the base from :data:`MIN_HEIGHT_KEYS` or :data:`MIN_LEVEL_KEYS`.
Values such as ``"12 m"`` are read.
"""

from __future__ import annotations

import re
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.worker.plausible import (
    MAX_BUILDING_HEIGHT_M,
    MAX_FOOTPRINT_WIDTH_M,
    MAX_HEIGHT_M,
    MIN_HEIGHT_M,
    SKIP_FOOTPRINT,
    SKIP_HEIGHT,
    SKIP_TALL,
    SKIP_TANGLE,
    crossings_exceed,
)

__all__ = [
    "HEIGHT_KEYS",
    "LEVEL_KEYS",
    "MIN_HEIGHT_KEYS",
    "MIN_LEVEL_KEYS",
    "PrismTable",
    "assemble_features",
    "heights_from_columns",
    "polygonal",
    "table_buildings",
]

HEIGHT_KEYS = ("height", "render_height", "measuredHeight", "building:height", "z")
"""Properties holding a footprint's roof height above the ground [m], in order of preference
(``render_height``: OpenMapTiles and Protomaps basemaps; ``z``: PLATEAU's vector tiles)."""
MIN_HEIGHT_KEYS = ("min_height", "render_min_height", "building:min_height", "base_height")
"""Properties holding the height of a footprint's base above the ground [m] (elevated parts)."""
LEVEL_KEYS = ("building:levels", "levels", "num_floors")
"""Storey counts, used × the storey height when no height is given (``num_floors``: Overture)."""
MIN_LEVEL_KEYS = ("building:min_level", "min_floor")
"""Storey counts below the base, × the storey height, when no base height is given."""

_NUM = re.compile(r"^\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(m|meter|meters|metre|metres)?\s*$")


@dataclass
class PrismTable:
    """Flat footprints with heights, one row per feature.

    ``geoms`` (n,) object array of shapely Polygon/MultiPolygon (None for a feature without geometry) in
    the file's CRS (x = east/longitude first), then, after conversion, in local metres; ``roof_rel_m``
    (n,) float64 roof height above the ground [m] (NaN: none given); ``base_rel_m`` (n,) base above the
    ground [m]; ``ids`` (n,) object array of str; ``names`` (n,) how a message names the feature.
    """

    geoms: NDArray[np.object_]
    roof_rel_m: F64
    base_rel_m: F64
    ids: NDArray[np.object_]
    names: NDArray[np.object_]

    def __len__(self) -> int:
        return len(self.geoms)

    def take(self, keep: NDArray[np.bool_] | I64) -> PrismTable:
        return PrismTable(self.geoms[keep], self.roof_rel_m[keep], self.base_rel_m[keep], self.ids[keep],
                          self.names[keep])


def _column_numbers(values: Any, key: str, names: NDArray[np.object_], raw: Any) -> F64:
    """A property column as float64 metres (NaN where missing): numbers as they are, strings like
    ``"12 m"`` parsed; a boolean or a non-numeric string is a :class:`ModelError` naming the feature."""
    a = np.asarray(values)
    if a.dtype.kind in "fiu":
        return a.astype(np.float64)
    if a.dtype.kind == "b":
        raise raw.error(str(names[0]), f"property {key!r} is a boolean, expected a number of metres")
    obj = a.astype(object)
    out = np.empty(len(obj))
    for i, v in enumerate(obj.tolist()):  # values arrive as Python objects (JSON, MVT, text columns)
        if type(v) is float or type(v) is int:
            out[i] = v
        elif v is None or v == "":
            out[i] = np.nan
        elif isinstance(v, bool):
            raise raw.error(str(names[i]), f"property {key!r} is a boolean, expected a number of metres")
        elif isinstance(v, int | float):
            out[i] = float(v)
        else:
            m = _NUM.match(str(v))
            if not m:
                raise raw.error(str(names[i]), f"property {key!r} = {v!r} is not a number (valid: 12, 12.5, '12 m')")
            out[i] = float(m.group(1))
    return out


def _first(columns: dict[str, Any], keys: tuple[str, ...], n: int, names: NDArray[np.object_], raw: Any) -> F64:
    """Per row, the value of the first of ``keys`` that has one (NaN where none has)."""
    out = np.full(n, np.nan)
    for key in keys:
        if key in columns:
            v = _column_numbers(columns[key], key, names, raw)
            fill = np.isnan(out) & np.isfinite(v)
            out[fill] = v[fill]
    return out


def heights_from_columns(columns: dict[str, Any], n: int, storey_h_m: float, names: NDArray[np.object_],
                         raw: Any) -> tuple[F64, F64]:
    """(roof above ground [m], NaN where no height is given; base above ground [m]) per row, from the
    property columns ``columns`` (name → (n,) values): see the module docstring for the keys."""
    h = _first(columns, HEIGHT_KEYS, n, names, raw)
    levels = _first(columns, LEVEL_KEYS, n, names, raw)
    h = np.where(np.isnan(h), levels * storey_h_m, h)
    base = _first(columns, MIN_HEIGHT_KEYS, n, names, raw)
    min_level = _first(columns, MIN_LEVEL_KEYS, n, names, raw)
    base = np.where(np.isnan(base), min_level * storey_h_m, base)
    return h, np.where(np.isnan(base), 0.0, base)


def polygonal(geoms: NDArray[np.object_]) -> NDArray[np.object_]:
    """The polygonal part of each geometry (a GeometryCollection's polygons as one MultiPolygon; None
    where there is none), vectorised."""
    import shapely

    out = np.asarray(geoms, dtype=object).copy()
    gt = shapely.get_type_id(out)
    mixed = np.flatnonzero((gt != 3) & (gt != 6) & (gt >= 0))
    if len(mixed):
        parts, idx = shapely.get_parts(out[mixed], return_index=True)
        pt = shapely.get_type_id(parts)
        polys = np.flatnonzero(pt == 3)
        multi = np.flatnonzero(pt == 6)
        if len(multi):  # multipolygons inside a collection: their polygons
            sub, sidx = shapely.get_parts(parts[multi], return_index=True)
            parts = np.concatenate([parts[polys], sub])
            idx = np.concatenate([idx[polys], idx[multi][sidx]])
        else:
            parts, idx = parts[polys], idx[polys]
        out[mixed] = None
        if len(parts):
            order = np.argsort(idx, kind="stable")
            parts, idx = parts[order], idx[order]
            u, first = np.unique(idx, return_index=True)
            counts = np.diff(np.r_[first, len(idx)])
            single = counts == 1
            out[mixed[u[single]]] = parts[first[single]]
            if (~single).any():
                many = np.isin(idx, u[~single])
                mp = shapely.multipolygons(parts[many], indices=np.unique(idx[many], return_inverse=True)[1])
                out[mixed[u[~single]]] = mp
    return out


def assemble_features(ring_xy: list[F64], ring_poly: list[int], poly_feat: list[int], n_feat: int) -> NDArray[np.object_]:
    """One footprint per feature from flat rings: ``ring_xy`` the rings' (k, 2) coordinates (each closed or
    not), ``ring_poly`` the polygon of each ring (its first ring is the shell, the others holes),
    ``poly_feat`` the feature of each polygon (non-decreasing). A feature with several polygons gets a
    MultiPolygon, one without any None; invalid ones are repaired (``make_valid``, polygonal part kept)."""
    import shapely

    out = np.full(n_feat, None, dtype=object)
    if not ring_xy:
        return out
    lens = np.array([len(r) for r in ring_xy])
    rings = shapely.linearrings(np.concatenate(ring_xy), indices=np.repeat(np.arange(len(lens)), lens))
    polys = shapely.polygons(rings, indices=np.asarray(ring_poly))
    pf = np.asarray(poly_feat, dtype=np.int64)
    counts = np.bincount(pf, minlength=n_feat)
    first = np.searchsorted(pf, np.arange(n_feat))
    single = counts == 1
    out[single] = polys[first[single]]
    multi = counts > 1
    if multi.any():
        many = np.isin(pf, np.flatnonzero(multi))
        out[multi] = shapely.multipolygons(polys[many], indices=np.unique(pf[many], return_inverse=True)[1])
    return out


def repair(geoms: NDArray[np.object_]) -> tuple[NDArray[np.object_], NDArray[np.bool_], int]:
    """The geometries with the invalid ones repaired (``make_valid``, polygonal part kept), unless a ring
    crosses itself more than :data:`~shadowmatch.worker.plausible.MAX_REPAIR_CROSSINGS` times (the repair's
    cost grows with the square of the crossings): (geometries, tangled (n,) bool: left as they were,
    number repaired). Only the invalid ones (a few per cent) are looked at one by one."""
    import shapely

    geoms = np.asarray(geoms, dtype=object).copy()
    tangled = np.zeros(len(geoms), dtype=bool)
    has = ~shapely.is_missing(geoms)
    bad = np.flatnonzero(has)
    bad = bad[~shapely.is_valid(geoms[bad])]
    if not len(bad):
        return geoms, tangled, 0
    for i in bad:
        rings = shapely.get_rings(shapely.get_parts(geoms[i]))
        tangled[i] = any(crossings_exceed(np.asarray(shapely.get_coordinates(r))[:-1]) for r in rings)
    fix = bad[~tangled[bad]]
    if len(fix):
        geoms[fix] = polygonal(shapely.make_valid(geoms[fix]))
    return geoms, tangled, len(fix)


def _exterior_vertices(geoms: NDArray[np.object_]) -> tuple[F64, I64]:
    """The outer-ring vertices of each footprint (closing vertex dropped) and the row each belongs to."""
    import shapely

    parts, pidx = shapely.get_parts(geoms, return_index=True)
    rings = shapely.get_exterior_ring(parts)
    xy, ridx = shapely.get_coordinates(rings, return_index=True)
    # drop each ring's closing vertex (its last)
    last = np.r_[ridx[1:] != ridx[:-1], True]
    return xy[~last], pidx[ridx[~last]]


def table_buildings(raw: Any, terrain: Any, *, merge: bool = True) -> list[Any]:
    """The buildings of ``raw.prisms`` (local metres) standing on ``terrain``, skipped features counted in
    ``raw.skipped``: base at the lowest ground under the footprint (outer vertices and an inner point) plus
    the base height, roof at their mean plus the roof height (as :func:`~shadowmatch.worker.loaders.buildings.
    prism_building`); with ``merge``, touching footprints of the same base and roof united
    (:func:`merge_coplanar`)."""
    import shapely

    from shadowmatch.worker.model import Building, ConstantTerrain

    t: PrismTable = raw.prisms
    n = len(t)
    if n == 0:
        return []
    problem = np.full(n, None, dtype=object)

    def flag(mask: NDArray[np.bool_], why: str) -> None:
        new = mask & (problem == None)  # noqa: E711 - elementwise
        problem[new] = why

    geoms = t.geoms
    flag(shapely.is_missing(geoms), "feature without geometry")
    ok = problem == None  # noqa: E711
    xy, at = shapely.get_coordinates(geoms[ok], return_index=True)
    nonfinite = np.zeros(n, dtype=bool)
    nonfinite[np.flatnonzero(ok)[np.unique(at[~np.isfinite(xy).all(axis=1)])]] = True
    flag(nonfinite, "NaN or infinite coordinate")
    b = np.full((n, 4), np.nan)
    flag(~np.isfinite(t.roof_rel_m), "no height property (height, measuredHeight, building:levels)")
    flag(t.roof_rel_m <= 0, "height not positive")
    # validity: repair the invalid ones (make_valid) unless a ring is too tangled to repair at a bounded cost
    ok = problem == None  # noqa: E711
    geoms = np.where(ok, geoms, None)
    geoms, tangled, repaired = repair(geoms)
    flag(tangled, SKIP_TANGLE)
    ok = problem == None  # noqa: E711
    flag(ok & shapely.is_missing(geoms), "zero area")
    ok = problem == None  # noqa: E711
    area = np.zeros(n)
    area[ok] = shapely.area(geoms[ok])
    flag(ok & ~(area > 1e-6), "zero area")
    ok = problem == None  # noqa: E711
    b[ok] = shapely.bounds(geoms[ok])
    flag(ok & (np.maximum(b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]) > MAX_FOOTPRINT_WIDTH_M), SKIP_FOOTPRINT)
    ok = problem == None  # noqa: E711
    # terrain under each footprint
    rows = np.flatnonzero(ok)
    g_min = np.zeros(n)
    g_mean = np.zeros(n)
    if isinstance(terrain, ConstantTerrain):
        g_min[:] = g_mean[:] = terrain.h_m
    elif len(rows):
        xy, at = _exterior_vertices(geoms[rows])
        rp = shapely.get_coordinates(shapely.point_on_surface(geoms[rows]))
        xy = np.concatenate([xy, rp])
        at = np.concatenate([at, np.arange(len(rows))])
        order = np.argsort(at, kind="stable")
        g = np.asarray(terrain.height_at(xy[order, 0], xy[order, 1]), dtype=np.float64)
        starts = np.flatnonzero(np.r_[True, at[order][1:] != at[order][:-1]])
        g_min[rows] = np.minimum.reduceat(g, starts)
        g_mean[rows] = np.add.reduceat(g, starts) / np.diff(np.r_[starts, len(g)])
    base = g_min + t.base_rel_m
    roof = g_mean + t.roof_rel_m
    with np.errstate(invalid="ignore"):
        flag(ok & ~(np.isfinite(base) & np.isfinite(roof)), "NaN or infinite coordinate")
        lo, hi = np.minimum(base, roof), np.maximum(base, roof)
        flag(ok & ((lo < MIN_HEIGHT_M) | (hi > MAX_HEIGHT_M)), SKIP_HEIGHT)
        flag(ok & (hi - base > MAX_BUILDING_HEIGHT_M), SKIP_TALL)
        flag(ok & ~(roof > base + 1e-3), "roof not above its base")
    ok = problem == None  # noqa: E711
    for why, k in Counter(p for p in problem.tolist() if p is not None).items():
        first = int(np.flatnonzero(problem == why)[0])
        raw.skipped[why] += k
        raw.examples.setdefault(why, f"feature {t.names[first]}")
    if repaired:
        raw.notes.append(f"{raw.path.name}: {repaired} self-intersecting footprints repaired (make_valid)")
    keep = np.flatnonzero(ok)
    fps, rows = merge_coplanar(geoms[keep], base[keep], roof[keep]) if merge else (geoms[keep], np.arange(len(keep)))
    if len(rows) < len(keep):
        raw.notes.append(f"{raw.path.name}: {len(keep) - len(rows)} footprints united with touching ones of the same "
                         "base and roof height (coplanar roof parts: no skymask bin changes)")
    keep = keep[rows]
    return Building.prisms(t.ids[keep].tolist(), fps, base[keep], roof[keep], t.roof_rel_m[keep])


def unite_groups(geoms: NDArray[np.object_], groups: I64) -> tuple[NDArray[np.object_], I64]:
    """The union of the geometries of each group (``groups`` (n,) group numbers): (one geometry per group, in
    group order; the first row of each group). United pairwise, rank by rank (vectorised)."""
    import shapely

    order = np.argsort(groups, kind="stable")
    g = groups[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    counts = np.diff(np.r_[starts, len(g)])
    acc = geoms[order[starts]].copy()
    for r in range(1, int(counts.max(initial=1))):
        has = np.flatnonzero(counts > r)
        acc[has] = shapely.union(acc[has], geoms[order[starts[has] + r]])
    return acc, order[starts]


def merge_coplanar(geoms: NDArray[np.object_], base_h_m: F64, roof_h_m: F64) -> tuple[NDArray[np.object_], I64]:
    """Prisms that touch or overlap and have exactly the same base and roof heights, united (connected
    components): (footprints, the first row of each). Exact: over a flat roof the highest point of a ray is
    where it enters the united footprint, so an edge between two such parts never holds a bin (and points
    on it are indoor either way); the union's outline is made of the parts' own edges."""
    import shapely
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(geoms)
    if n < 2:
        return geoms, np.arange(n, dtype=np.int64)
    a, b = shapely.STRtree(geoms).query(geoms, predicate="intersects")
    same = (a < b) & (roof_h_m[a] == roof_h_m[b]) & (base_h_m[a] == base_h_m[b])
    a, b = a[same], b[same]
    if not len(a):
        return geoms, np.arange(n, dtype=np.int64)
    _, grp = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)), directed=False)
    united, first = unite_groups(geoms, grp.astype(np.int64))
    order = np.argsort(first, kind="stable")  # keep the rows' order
    return polygonal(united[order]), first[order]
