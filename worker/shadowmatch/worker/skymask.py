"""The skymask driver: the building boundary of each point from an edge set, exact at bin centres.

**What a bin holds** (the same definition as :mod:`shadowmatch.core.edges`): bin ``k`` of ``n_az``
holds the elevation [deg] and horizontal distance [m] of the highest building point **on the ray at
the bin's centre azimuth** (k + ½)·360/n_az (clockwise from true north), together with the index of
the building edge that point lies on. Not the maximum over the bin. Open sky (nothing above the
point's horizontal plane) is elevation 0, distance +inf, edge −1.

:func:`skymask` sorts the edges into a **two-level uniform grid** (:func:`_grid_index`): square cells
(``cell_m``, default 64 m) by edge midpoint, cells into blocks of ``block_cells``² cells, each with a
bounding circle and a maximum height, and runs the numba kernel
(:func:`shadowmatch.worker.kernel.project_points`, which explains the silhouette test, the projection
and the culls) over them.

**Frames.** Points and edges are in one frame, the tile frame (ENU about the tile centre at height
0); :mod:`shadowmatch.worker.grid` maps model edges there exactly through ECEF. The ray-cast
reference that checks the kernel is :mod:`shadowmatch.worker.raycast`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shadowmatch.core.arrays import F32, F64, I64
from shadowmatch.core.edges import OPEN_SKY, bin_centers_deg
from shadowmatch.core.errors import InputError
from shadowmatch.worker.edgesets import EdgeSet
from shadowmatch.worker.kernel import project_points

__all__ = ["CULL_MIN_EDGES", "STAT_NAMES", "SkymaskResult", "skymask"]


@dataclass(frozen=True, eq=False)
class SkymaskResult:
    """Kernel output for P points: ``bin_edge`` (P, n_az) int64 index into the edge set (−1 open
    sky), ``el_deg`` (P, n_az) float32 [deg], ``dist_m`` (P, n_az) float32 horizontal distance [m]."""

    bin_edge: I64
    el_deg: F32
    dist_m: F32
    stats: dict[str, int] = field(default_factory=dict)


STAT_NAMES = ("blocks_checked", "cells_checked", "edges_tested", "edges_projected", "edges_binned", "bin_updates")
"""Work counters of :func:`skymask` (totals over all points), reported in ``SkymaskResult.stats``."""


def _grid_index(edges_m: F64, cell_m: float, block_cells: int) -> tuple[I64, list[F64 | I64]]:
    """Sort edges into square cells (by midpoint) grouped into blocks of ``block_cells``² cells.

    Blocks are ordered by distance from the frame origin, cells within a block likewise, edges within
    a cell by index (deterministic). Returns the edge order and the cell and block arrays.
    """
    mx = 0.5 * (edges_m[:, 0] + edges_m[:, 3])
    my = 0.5 * (edges_m[:, 1] + edges_m[:, 4])
    ix = np.floor(mx / cell_m).astype(np.int64)
    iy = np.floor(my / cell_m).astype(np.int64)
    bx = np.floor_divide(ix, block_cells)
    by = np.floor_divide(iy, block_cells)
    bm = block_cells * cell_m
    bcx = (bx + 0.5) * bm
    bcy = (by + 0.5) * bm
    ccx = (ix + 0.5) * cell_m
    ccy = (iy + 0.5) * cell_m
    span_y = iy.max() - iy.min() + 1
    cid = (ix - ix.min()) * span_y + (iy - iy.min())
    bid = (bx - bx.min()) * (by.max() - by.min() + 1) + (by - by.min())
    order = np.lexsort((np.arange(len(mx)), cid, np.hypot(ccx, ccy), bid, np.hypot(bcx, bcy)))
    e = edges_m[order]
    cid_s = cid[order]
    bid_s = bid[order]
    cs = np.flatnonzero(np.r_[True, cid_s[1:] != cid_s[:-1]])
    cell_start = np.r_[cs, len(order)].astype(np.int64)
    ccx_s, ccy_s = ccx[order], ccy[order]
    r_e = np.maximum(np.hypot(e[:, 0] - ccx_s, e[:, 1] - ccy_s), np.hypot(e[:, 3] - ccx_s, e[:, 4] - ccy_s))
    z_e = np.maximum(e[:, 2], e[:, 5])
    cell_cx, cell_cy = ccx_s[cs], ccy_s[cs]
    cell_r = np.maximum.reduceat(r_e, cs)
    cell_z = np.maximum.reduceat(z_e, cs)
    cell_bid = bid_s[cs]
    bs = np.flatnonzero(np.r_[True, cell_bid[1:] != cell_bid[:-1]])
    blk_start = np.r_[bs, len(cs)].astype(np.int64)
    bcx_s, bcy_s = bcx[order][cs], bcy[order][cs]
    blk_cx, blk_cy = bcx_s[bs], bcy_s[bs]
    rb = np.hypot(cell_cx - bcx_s, cell_cy - bcy_s) + cell_r
    blk_r = np.maximum.reduceat(rb, bs)
    blk_z = np.maximum.reduceat(cell_z, bs)
    blk_dc = np.hypot(blk_cx, blk_cy)
    return order, [cell_start, cell_cx, cell_cy, cell_r, cell_z, blk_start, blk_cx, blk_cy, blk_r, blk_z, blk_dc]


CULL_MIN_EDGES = 400
"""Below this many edges :func:`skymask` visits every edge by default (measured: the culls only pay
off for larger models)."""


def skymask(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges: EdgeSet,
    n_az: int = 360,
    *,
    cell_m: float = 64.0,
    block_cells: int = 4,
    cull: bool | None = None,
    values: bool = True,
) -> SkymaskResult:
    """The building boundary of each point from an edge set, exact at bin centres.

    ``px_m, py_m, pz_m``: (P,) point positions [m] in the edge set's frame (the kernel's spatial
    grid is centred on the frame origin, so use a frame near the points: the tile frame);
    ``edges``: candidate edges in that frame; ``n_az``: azimuth bins; ``cell_m``: culling grid cell
    size [m], grouped in blocks of ``block_cells``² cells; ``cull``: use the culls (default: when
    there are more than :data:`CULL_MIN_EDGES` edges; below that they cost more than they save),
    ``False`` visits every edge (for checks); ``values=False`` skips ``el_deg``/``dist_m``
    (left 0/inf: the build only needs ``bin_edge``). Returns a :class:`SkymaskResult` whose
    ``bin_edge`` indexes ``edges``.
    """
    if not 1 <= n_az <= 65535:
        raise InputError(f"n_az must be in [1, 65535], got {n_az}")
    if not cell_m > 0:
        raise InputError(f"cell_m must be positive, got {cell_m}")
    px = np.ascontiguousarray(px_m, dtype=np.float64)
    py = np.ascontiguousarray(py_m, dtype=np.float64)
    pz = np.ascontiguousarray(np.broadcast_to(np.asarray(pz_m, dtype=np.float64), px.shape))
    n_p = len(px)
    out_idx = np.full((n_p, n_az), OPEN_SKY, dtype=np.int64)
    out_el = np.zeros((n_p, n_az), dtype=np.float32)
    out_dist = np.full((n_p, n_az), np.inf, dtype=np.float32)
    if n_p == 0 or len(edges) == 0:
        return SkymaskResult(out_idx, out_el, out_dist)
    if cull is None:
        cull = len(edges) > CULL_MIN_EDGES
    stats = np.zeros(8, dtype=np.int64)
    order, grid = _grid_index(edges.edges_m, cell_m, max(1, int(block_cells)))
    th = np.radians(bin_centers_deg(n_az))
    project_points(
        px, py, pz,
        np.ascontiguousarray(edges.edges_m[order]),
        np.ascontiguousarray(edges.n1[order]),
        np.ascontiguousarray(edges.n2[order]),
        np.ascontiguousarray(edges.always[order]),
        *grid, n_az, np.sin(th), np.cos(th),
        out_idx, out_el, out_dist, bool(cull), bool(values), stats,
    )
    # Back to the caller's edge numbering.
    hit = out_idx >= 0
    out_idx[hit] = order[out_idx[hit]]
    return SkymaskResult(out_idx, out_el, out_dist, dict(zip(STAT_NAMES, (int(v) for v in stats), strict=False)))
