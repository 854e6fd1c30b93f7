"""The skymask driver: the building boundary of each point from an edge set, exact at bin centres.

**What a bin holds** (the same definition as :mod:`shadowmatch.core.tiles.edges`): bin ``k`` of ``n_az``
holds the elevation [deg] and horizontal distance [m] of the highest building point **on the ray at
the bin's centre azimuth** (k + ½)·360/n_az (clockwise from true north), together with the index of
the building edge that point lies on. Not the maximum over the bin. Open sky (nothing above the
point's horizontal plane) is elevation 0, distance +inf, edge −1.

:func:`skymask` sorts the edges into a **two-level uniform grid** (:func:`_grid_index`): square cells
(``cell_m``) by edge midpoint, cells into blocks of ``block_cells``² cells, each with a
bounding circle and a maximum height, and runs the numba kernel
(:func:`shadowmatch.worker.kernel.project_points`, which explains the silhouette test, the projection
and the culls) over them; with the culls, by squares of neighbouring points
(:func:`shadowmatch.worker.kernel_groups.project_groups`: one visit of the grid per square, the same winners).

**Frames.** Points and edges are in one frame, the tile frame (ENU about the tile centre at height
0); :mod:`shadowmatch.worker.grid` maps model edges there exactly through ECEF. The ray-cast
reference that checks the kernel is :mod:`shadowmatch.worker.raycast`.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from shadowmatch.core.arrays import F32, F64, I64, Bool
from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles.edges import OPEN_SKY, bin_centers_deg
from shadowmatch.worker.edgesets import EdgeSet
from shadowmatch.worker.kernel import (
    cell_bounds,
    cell_coords,
    cell_sort,
    far_lists,
    gather_edges,
    project_points,
    runs_in_point_order,
    transform_and_cull,
)
from shadowmatch.worker.kernel_groups import project_groups

__all__ = ["COARSE_GRID", "CULL_MIN_EDGES", "FAR_GROUPS", "FINE_GRID", "FINE_GRID_MAX_EDGE_M", "STAT_NAMES", "SkymaskResult",
           "candidate_edges", "grid_for", "serpentine", "skymask", "tile_candidates"]


@dataclass(frozen=True, eq=False)
class SkymaskResult:
    """Kernel output for P points: ``bin_edge`` (P, n_az) int64 index into the edge set (−1 open
    sky), ``el_deg`` (P, n_az) float32 [deg], ``dist_m`` (P, n_az) float32 horizontal distance [m]
    (with ``bins=False``/``values=False``: empty (0, n_az) arrays); the runs of bins won by one edge,
    points in order, each point's runs from bin 0: ``run_counts`` (P,), ``run_lengths`` and
    ``run_edges`` (n_runs,) (as :func:`shadowmatch.core.tiles.edges.runs_from_bin_edges` of ``bin_edge``)."""

    bin_edge: I64
    el_deg: F32
    dist_m: F32
    stats: dict[str, int] = field(default_factory=dict)
    run_counts: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    run_lengths: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    run_edges: I64 = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


STAT_NAMES = ("blocks_checked", "cells_checked", "edges_tested", "edges_projected", "edges_binned", "bin_updates",
              "warm_edges", "tile_culled", "far_cells_checked", "far_cells_opened")
"""Work counters of :func:`skymask` (totals over all points), reported in ``SkymaskResult.stats``."""


def _grid_index(edges_m: F64, cell_m: float, block_cells: int) -> tuple[I64, list[F64 | I64]]:
    """Sort edges into square cells (by midpoint) grouped into blocks of ``block_cells``² cells.

    Blocks are ordered by distance from the frame origin, cells within a block likewise, edges within
    a cell by index (deterministic). Returns the edge order and the cell and block arrays.
    """
    ix, iy = cell_coords(np.ascontiguousarray(edges_m, dtype=np.float64), float(cell_m))
    span_y = iy.max() - iy.min() + 1
    cid = (ix - ix.min()) * span_y + (iy - iy.min())
    # the edges by cell (within a cell by index), then the cells in their visiting order: blocks by distance of
    # their centres from the origin, cells within a block likewise (ties by number)
    by_cell = cell_sort(cid)
    cid_c = cid[by_cell]
    first = np.flatnonzero(np.r_[True, cid_c[1:] != cid_c[:-1]])
    n_in = np.diff(np.r_[first, len(cid_c)])
    cix, ciy = ix[by_cell[first]], iy[by_cell[first]]
    bx = np.floor_divide(cix, block_cells)
    by = np.floor_divide(ciy, block_cells)
    bm = block_cells * cell_m
    bcx = (bx + 0.5) * bm
    bcy = (by + 0.5) * bm
    ccx = (cix + 0.5) * cell_m
    ccy = (ciy + 0.5) * cell_m
    bid = (bx - bx.min()) * (by.max() - by.min() + 1) + (by - by.min())
    rank = np.lexsort((cid_c[first], np.hypot(ccx, ccy), bid, np.hypot(bcx, bcy)))
    cell_start = np.r_[0, np.cumsum(n_in[rank])].astype(np.int64)
    order = by_cell[np.repeat(first[rank] - cell_start[:-1], n_in[rank]) + np.arange(len(cid))]
    cell_cx, cell_cy = ccx[rank], ccy[rank]
    cell_r, cell_z, cell_box = cell_bounds(np.ascontiguousarray(edges_m, dtype=np.float64), order, cell_start,
                                           cell_cx, cell_cy)
    cell_bid = bid[rank]
    bs = np.flatnonzero(np.r_[True, cell_bid[1:] != cell_bid[:-1]])
    blk_start = np.r_[bs, len(rank)].astype(np.int64)
    bcx_s, bcy_s = bcx[rank], bcy[rank]
    blk_cx, blk_cy = bcx_s[bs], bcy_s[bs]
    rb = np.hypot(cell_cx - bcx_s, cell_cy - bcy_s) + cell_r
    blk_r = np.maximum.reduceat(rb, bs)
    blk_z = np.maximum.reduceat(cell_z, bs)
    blk_dc = np.hypot(blk_cx, blk_cy)
    blk_box = np.column_stack([np.minimum.reduceat(cell_box[:, 0], bs), np.minimum.reduceat(cell_box[:, 1], bs),
                               np.maximum.reduceat(cell_box[:, 2], bs), np.maximum.reduceat(cell_box[:, 3], bs)])
    return order, [cell_start, cell_cx, cell_cy, cell_r, cell_z, cell_box, blk_start, blk_cx, blk_cy, blk_r, blk_z,
                   blk_dc, blk_box]


def serpentine(outdoor: Bool, points_per_side: int) -> I64:
    """A visiting order for a tile's outdoor points (numbered in row-major order of the ``outdoor`` grid
    mask): row by row, alternately west to east and east to west, so consecutive points are neighbours."""
    n = int(points_per_side)
    grid = np.full(n * n, -1, dtype=np.int64)
    grid[np.asarray(outdoor, dtype=bool)] = np.arange(int(np.count_nonzero(outdoor)), dtype=np.int64)
    g = grid.reshape(n, n).copy()
    g[1::2] = g[1::2, ::-1]
    v = g.ravel()
    return v[v >= 0]


def candidate_edges(px: F64, py: F64, pz: F64, edges: EdgeSet) -> Bool:
    """Edges that may pass the kernel's per-point tests for some point of the set (an exact, conservative
    tile-level cull): False only for edges entirely below every point, or whose silhouette test fails
    for every point of the points' bounding box (both of its signs fixed over the box, opposite).

    The silhouette test's two signs ``Ni·(A − P)`` are linear in P, so over the box they are extreme at
    its 8 corners; a sign counts as fixed only with a margin far above rounding (1e-9 of the terms'
    size), so wherever this says "fails", the kernel's own floating-point test fails too.
    """
    keep, _ = _box_cull(px, py, pz, edges, None)
    mask = np.zeros(len(edges), dtype=bool)
    mask[keep] = True
    return mask


def _box_corners(px: F64, py: F64, pz: F64) -> tuple[F64, float]:
    zmin = float(np.min(pz))
    cx = (float(np.min(px)), float(np.max(px)))
    cy = (float(np.min(py)), float(np.max(py)))
    cz = (zmin, float(np.max(pz)))
    return np.array([(x, y, z) for x in cx for y in cy for z in cz]), zmin


def _box_cull(px: F64, py: F64, pz: F64, edges: EdgeSet, affine: F64 | None) -> tuple[I64, EdgeSet]:
    """(indices kept by :func:`candidate_edges`, those edges) for the points ``px, py, pz`` given in the
    frame that ``affine`` (3, 4) [R | t] maps the edges to (None: the edges' own frame)."""
    corners, zmin = _box_corners(px, py, pz)
    rot = np.eye(3) if affine is None else np.ascontiguousarray(affine[:, :3])
    shift = np.zeros(3) if affine is None else np.ascontiguousarray(affine[:, 3])
    keep, e, n1, n2 = transform_and_cull(
        np.ascontiguousarray(edges.edges_m), np.ascontiguousarray(edges.n1), np.ascontiguousarray(edges.n2),
        np.ascontiguousarray(edges.always), rot, shift, corners, zmin, affine is not None)
    return keep, EdgeSet(e, n1, n2, edges.always[keep])


def tile_candidates(px_m: F64, py_m: F64, pz_m: F64, edges: EdgeSet, affine: F64) -> EdgeSet:
    """The edges mapped by ``affine`` (3, 4) [R | t] (an exact rigid motion: ECEF → tile frame) that
    :func:`candidate_edges` keeps for the points (given in the output frame), in their order: the transform
    and the tile cull in one compiled pass over the model's edges (the build runs it once per tile)."""
    return _box_cull(np.asarray(px_m, dtype=np.float64), np.asarray(py_m, dtype=np.float64),
                     np.asarray(pz_m, dtype=np.float64), edges, np.asarray(affine, dtype=np.float64))[1]


NEAR_M = 150.0
"""Blocks of the culling grid whose centre is within this distance [m] of the frame origin (the tile centre)
are visited block by block for every point; the cells of the others go into the far field's per-bin lists
(``far_field=True``, with the culls), one set of lists per group of points (:data:`FAR_GROUPS`): looked at only
in the bins where their bound over the group is above the point's boundary (docs/worker.md, "The far field")."""

FAR_GROUPS = 2
"""The far field's lists are made per group of a tile's points: ``FAR_GROUPS``² squares (a smaller bounding
circle per list: each far cell goes into fewer bins' lists, and its bound is tighter)."""

GROUP_M = 3.0
"""With the culls and the warm start, points are processed in squares of this side [m]
(:func:`shadowmatch.worker.kernel_groups.project_groups`: one visit of the culling grid per square); 0 (``group_m``)
visits the grid for every point (:func:`shadowmatch.worker.kernel.project_points`). Results do not depend on it."""

FAR_GROUP_MIN_POINTS = 16
"""Fewer points than this per group (on average): one group."""

CULL_MIN_EDGES = 400
"""Below this many edges :func:`skymask` visits every edge by default (measured: the culls only pay
off for larger models)."""

COARSE_GRID = (64.0, 4)
"""Culling grid (cell [m], cells per block side) for models of long edges (LoD1 prisms: walls of tens
of metres)."""

FINE_GRID = (8.0, 8)
"""Culling grid for models of short edges (LoD2 and other meshes: roofs and walls in triangles; footprints
digitised in short segments)."""

FINE_GRID_MAX_EDGE_M = 15.0
""":func:`grid_for` takes :data:`FINE_GRID` when the median horizontal edge length is below this [m].

Chosen on the Zurich LoD2 sample (8 tiles, median edge 0.7–11.8 m: the 8 m grid 15–27 % faster per tile
than the 64 m one) and the synthetic dense district (median 24–29 m: the 8 m grid 1.6–2.1× slower per
tile); checked on the Delft and Rotterdam samples, which it was not chosen on (see the worker's docs)."""


def grid_for(edges_m: F64) -> tuple[float, int]:
    """The culling grid (cell size [m], cells per block side) for an edge set: :data:`FINE_GRID` for
    short edges (median horizontal length below :data:`FINE_GRID_MAX_EDGE_M`), else :data:`COARSE_GRID`.

    Near a point a cell is processed whole (its angular span is too wide to test), so with meshes a 64 m
    cell means testing hundreds of short edges per point; with long edges small cells only multiply the
    cells to check (an edge's cell circle must reach both its ends). Any grid gives the same winners.
    """
    e = np.asarray(edges_m, dtype=np.float64)
    if len(e) == 0:
        return COARSE_GRID
    dx = e[:, 3] - e[:, 0]
    dy = e[:, 4] - e[:, 1]
    length_m = np.sqrt(dx * dx + dy * dy)  # (np.hypot takes 3x as long on a dense tile's 75,000 edges)
    return FINE_GRID if float(np.median(length_m)) < FINE_GRID_MAX_EDGE_M else COARSE_GRID


def skymask(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges: EdgeSet,
    n_az: int = 360,
    *,
    cell_m: float | None = None,
    block_cells: int | None = None,
    cull: bool | None = None,
    values: bool = True,
    bins: bool = True,
    warm: bool | None = None,
    tile_cull: bool | None = None,
    visit: I64 | None = None,
    far_field: bool = True,
    near_m: float | None = None,
    far_groups: int = FAR_GROUPS,
    group_m: float | None = None,
) -> SkymaskResult:
    """The building boundary of each point from an edge set, exact at bin centres.

    ``px_m, py_m, pz_m``: (P,) point positions [m] in the edge set's frame (the kernel's spatial
    grid is centred on the frame origin, so use a frame near the points: the tile frame);
    ``edges``: candidate edges in that frame; ``n_az``: azimuth bins; ``cell_m``: culling grid cell
    size [m], grouped in blocks of ``block_cells``² cells (default: :func:`grid_for` the candidate
    edges; ``block_cells`` alone defaults to 4; results do not depend on the grid, speed does);
    ``cull``: use the culls (default: when
    there are more than :data:`CULL_MIN_EDGES` edges; below that they cost more than they save),
    ``False`` visits every edge (for checks); ``values=False`` skips ``el_deg``/``dist_m`` and
    ``bins=False`` ``bin_edge`` (the build only needs the runs); ``warm`` (default: with the culls)
    the warm start, ``tile_cull`` :func:`candidate_edges` (default: on, or as ``cull`` when that is
    given: ``cull=False`` alone visits every edge); ``visit`` the
    order in which points are processed (a permutation; results do not depend on it, speed does:
    :func:`serpentine` for a tile); ``group_m`` the side [m] of the squares of points that share one visit of
    the grid (default :data:`GROUP_M` with the culls and the warm start; 0: point by point; results do not
    depend on it). Returns a :class:`SkymaskResult` whose ``bin_edge`` and
    ``run_edges`` index ``edges``.
    """
    if not 1 <= n_az <= 65535:
        raise InputError(f"n_az must be in [1, 65535], got {n_az}")
    if cell_m is not None and not cell_m > 0:
        raise InputError(f"cell_m must be positive, got {cell_m}")
    if group_m is not None and not (math.isfinite(group_m) and group_m >= 0):
        raise InputError(f"group_m must be a finite side >= 0 [m], got {group_m}")
    px = np.ascontiguousarray(px_m, dtype=np.float64)
    py = np.ascontiguousarray(py_m, dtype=np.float64)
    pz = np.ascontiguousarray(np.broadcast_to(np.asarray(pz_m, dtype=np.float64), px.shape))
    n_p = len(px)
    out_idx = np.full((n_p if bins else 0, n_az), OPEN_SKY, dtype=np.int64)
    out_el = np.zeros((n_p if values else 0, n_az), dtype=np.float32)
    out_dist = np.full((n_p if values else 0, n_az), np.inf, dtype=np.float32)
    if n_p == 0 or len(edges) == 0:
        return _all_sky(out_idx, out_el, out_dist, n_p, n_az, {})
    explicit = cull is not None
    if cull is None:
        cull = len(edges) > CULL_MIN_EDGES
    if warm is None:
        warm = bool(cull)
    if tile_cull is None:  # cheap at any size (TST, 274 edges, grid culls off: 11 % less kernel time)
        tile_cull = bool(cull) if explicit else True
    stats = np.zeros(len(STAT_NAMES), dtype=np.int64)
    keep = np.arange(len(edges), dtype=np.int64)
    if tile_cull:
        keep = np.flatnonzero(candidate_edges(px, py, pz, edges))
        stats[7] = len(edges) - len(keep)
        if len(keep) == 0:
            return _all_sky(out_idx, out_el, out_dist, n_p, n_az, _stats(stats))
    sub = edges.subset(keep) if len(keep) < len(edges) else edges
    grid_cell_m, grid_block = grid_for(sub.edges_m) if cell_m is None else (cell_m, COARSE_GRID[1])
    if block_cells is not None:
        grid_block = block_cells
    order, grid = _grid_index(sub.edges_m, grid_cell_m, max(1, int(grid_block)))
    th = np.radians(bin_centers_deg(n_az))
    if visit is None:
        visit = np.arange(n_p, dtype=np.int64)
    visit = np.ascontiguousarray(visit, dtype=np.int64)
    if visit.shape != (n_p,) or not np.array_equal(np.sort(visit), np.arange(n_p)):
        raise InputError("visit must be a permutation of the points")
    order = keep[order]
    dummy = np.zeros((1, 1), dtype=np.float32)
    use_far = bool(cull) and far_field
    near = NEAR_M if near_m is None else near_m
    # the rows gathered in one compiled pass (a dense Shinjuku tile's 75,000 edges: 3.6 ms, against 5.4 ms for four
    # np.take; fancy indexing took 4-6 ms per array)
    args_e = (*gather_edges(np.ascontiguousarray(edges.edges_m), np.ascontiguousarray(edges.n1),
                            np.ascontiguousarray(edges.n2), np.ascontiguousarray(edges.always), order), order)
    trig = (np.sin(th), np.cos(th), *_inverse_directions(th))
    has_far = use_far and int(np.searchsorted(grid[11], near, side="right")) < len(grid[11])
    groups = _far_groups(px, py, visit, int(far_groups) if has_far else 1)
    g_side = (GROUP_M if group_m is None else float(group_m)) if (cull and warm) else 0.0
    w_prev = np.zeros(0, dtype=np.int64)
    edges_g: list[I64] = []
    lens_g: list[I64] = []
    n_runs = 0
    start_all = np.zeros(n_p, dtype=np.int64)
    counts = np.zeros(n_p, dtype=np.int64)
    for gi in groups:  # the points of each group in visiting order; each group has far lists of its own
        one = len(groups) == 1
        gx, gy, gz = (px, py, pz) if one else (px[gi], py[gi], pz[gi])
        g_visit = visit if one else np.arange(len(gi), dtype=np.int64)
        g_idx = out_idx if (one or not bins) else np.full((len(gi), n_az), OPEN_SKY, dtype=np.int64)
        g_el = out_el if (one or not values) else np.zeros((len(gi), n_az), dtype=np.float32)
        g_dist = out_dist if (one or not values) else np.full((len(gi), n_az), np.inf, dtype=np.float32)
        far = _far_field(gx, gy, gz, grid, n_az, use_far, near)
        if g_side > 0.0:
            p_visit, p_start = _point_groups(gx, gy, g_visit, g_side)
            start, count, r_edge, r_len, w_prev = project_groups(
                gx, gy, gz, p_visit, p_start, w_prev, *args_e, *grid, n_az, *trig,
                g_idx if bins else np.zeros((1, 1), dtype=np.int64), g_el if values else dummy,
                g_dist if values else dummy, bool(bins), bool(values), stats, *far,
            )
        else:
            start, count, r_edge, r_len = project_points(
                gx, gy, gz, g_visit, *args_e, *grid, n_az, *trig,
                g_idx if bins else np.zeros((1, 1), dtype=np.int64), g_el if values else dummy,
                g_dist if values else dummy, bool(cull), bool(warm), bool(bins), bool(values), stats, *far,
            )
        if one:
            start_all, counts = start, count
        else:
            start_all[gi] = start + n_runs
            counts[gi] = count
            if bins:
                out_idx[gi] = g_idx
            if values:
                out_el[gi] = g_el
                out_dist[gi] = g_dist
        edges_g.append(r_edge)
        lens_g.append(r_len)
        n_runs += len(r_edge)
    r_edge = edges_g[0] if len(edges_g) == 1 else np.concatenate(edges_g)
    r_len = lens_g[0] if len(lens_g) == 1 else np.concatenate(lens_g)
    # The runs in point order (the kernel wrote them in visiting order).
    if len(groups) == 1 and g_side == 0.0 and np.array_equal(visit, np.arange(n_p)):
        r_edges, r_lens = r_edge, r_len
    else:
        r_edges, r_lens = runs_in_point_order(start_all, counts, r_edge, r_len)
    return SkymaskResult(out_idx, out_el, out_dist, _stats(stats), counts, r_lens, r_edges)


def _far_groups(px: F64, py: F64, visit: I64, per_side: int) -> list[I64]:
    """The points cut into ``per_side``² groups by position (a square grid over their bounding box), each
    group's points in visiting order; groups of fewer than :data:`FAR_GROUP_MIN_POINTS` points, and every
    point when ``per_side`` is 1, stay in one group."""
    n_p = len(px)
    if per_side <= 1 or n_p < FAR_GROUP_MIN_POINTS * per_side * per_side:
        return [visit]
    x0, y0 = float(px.min()), float(py.min())
    side = max(float(px.max()) - x0, float(py.max()) - y0) * (1.0 + 1e-12) + 1e-9
    gx = np.minimum((px - x0) * (per_side / side), per_side - 1).astype(np.int64)
    gy = np.minimum((py - y0) * (per_side / side), per_side - 1).astype(np.int64)
    gid = (gy * per_side + gx)[visit]
    order = np.argsort(gid, kind="stable")
    bounds = np.flatnonzero(np.r_[True, gid[order][1:] != gid[order][:-1], True])
    return [visit[order[a:b]] for a, b in itertools.pairwise(bounds)]


def _point_groups(px: F64, py: F64, visit: I64, side_m: float) -> tuple[I64, I64]:
    """The points of ``visit`` cut into squares of ``side_m`` [m] (a grid from their lowest corner) for
    :func:`~shadowmatch.worker.kernel_groups.project_groups`: ``(order, start)``, group ``g`` the points
    ``order[start[g] : start[g + 1]]`` (in ``visit`` order), the squares row by row, alternately west to east and
    east to west, so that each group follows a neighbour."""
    v = np.asarray(visit, dtype=np.int64)
    x, y = px[v], py[v]
    ix = np.floor((x - float(x.min())) / side_m).astype(np.int64)
    iy = np.floor((y - float(y.min())) / side_m).astype(np.int64)
    ix = np.where(iy % 2 == 1, ix.max() - ix, ix)
    key = iy * (int(ix.max()) + 1) + ix
    order = np.argsort(key, kind="stable")
    k = key[order]
    start = np.flatnonzero(np.r_[True, k[1:] != k[:-1], True]).astype(np.int64)
    return v[order], start


def _far_field(px: F64, py: F64, pz: F64, grid: list[F64 | I64], n_az: int, on: bool,
               near_m: float) -> tuple[int, bool, I64, I64, F64, F64]:
    """The kernel's far-field arguments: blocks whose centre is within ``near_m`` of the frame origin are near
    (visited block by block), the cells of the others are put in per-bin lists
    (:func:`shadowmatch.worker.kernel.far_lists`) against the points' bounding circle."""
    blk_start, blk_dc = grid[6], grid[11]
    n_blk = len(blk_dc)
    n_near = int(np.searchsorted(blk_dc, near_m, side="right")) if on else n_blk
    if n_near >= n_blk:
        z = np.zeros(1, dtype=np.int64)
        return n_blk, False, np.zeros(n_az + 1, dtype=np.int64), z, np.zeros(1), np.zeros(1)
    tx, ty = 0.5 * (float(px.min()) + float(px.max())), 0.5 * (float(py.min()) + float(py.max()))
    rho = float(np.max(np.hypot(px - tx, py - ty))) * (1.0 + 1e-12) + 1e-9
    start, cell, ub, level = far_lists(grid[1], grid[2], grid[3], grid[4], int(blk_start[n_near]), tx, ty, rho,
                                       float(np.min(pz)), n_az)
    return n_near, True, start, cell, ub, level


def _inverse_directions(th: F64) -> tuple[F64, F64]:
    """1 / sin θ and 1 / cos θ of the bin-centre azimuths, ±1e300 where the ray is parallel to an axis."""
    s, c = np.sin(th), np.cos(th)
    with np.errstate(divide="ignore"):
        inv_s = np.where(np.abs(s) > 1e-12, 1.0 / s, 1e300)
        inv_c = np.where(np.abs(c) > 1e-12, 1.0 / c, 1e300)
    return inv_s, inv_c


def _stats(stats: I64) -> dict[str, int]:
    return dict(zip(STAT_NAMES, (int(v) for v in stats), strict=False))


def _all_sky(out_idx: I64, out_el: F32, out_dist: F32, n_p: int, n_az: int, stats: dict[str, int]) -> SkymaskResult:
    """Open sky at every point (no edge can be seen)."""
    return SkymaskResult(out_idx, out_el, out_dist, stats, np.ones(n_p, dtype=np.int64),
                         np.full(n_p, n_az, dtype=np.int64), np.full(n_p, OPEN_SKY, dtype=np.int64))
