"""Run ends predicted from the edges' geometry: what tile format version 2 stores instead of run lengths.

Seen from a point, the boundary is the highest edge at each azimuth. So the run of edge ``a`` that starts at bin
``k`` and is followed by a run of edge ``b`` ends, as a rule, at the first bin centre past ``a``'s far endpoint,
or at the first bin centre inside ``b``'s azimuth span where ``b``'s line rises above ``a``'s, whichever comes
first (after open sky: where ``b``'s span begins). Format version 2 (docs/tile-format.md §7) stores per run only
the difference between its true end and that prediction, almost always 0; a decoder that knows each point's
sequence of edges recovers the lengths.

The prediction must come out the same in every decoder, to the bit: a comparison that went the other way at a
near-tie would move a run end, and the residuals would then put a whole run on the wrong edge. So it is defined on
inputs that every decoder has exactly and in arithmetic that every IEEE 754 implementation rounds the same way
(binary32 for the arctangent, binary64 for the rest):

* the edges in whole quanta as the tile stores them, the points' heights in whole quanta (ground + height above
  ground), and the points' horizontal positions from the tile's stored *prediction frame*, an affine map of the
  grid indices (``e = e0 + col·ce + row·re``, the same for ``n``), not from the geodetic point positions whose
  sines and cosines differ between math libraries;
* only ``+ − × ÷``, comparisons, ``floor``/``ceil``, and an arctangent polynomial (:func:`atan2_poly`) evaluated
  in a stated order; no fused multiply-add (numba is compiled without fastmath; JavaScript and numpy round each
  operation).

This module holds the numpy implementation (the encoder's residuals, and the decoder where numba is missing);
``_runpredict_kernels.py`` holds the same arithmetic compiled. Tests check that both give the same lengths as the
tiles' true ones, and the shared vectors that JavaScript's do.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.tiles.compiled import kernels
from shadowmatch.core.tiles.fastatan import _COEF_RAD

__all__ = ["atan2_poly", "frame_positions", "lengths_from_residuals", "prediction_frame", "residuals", "tile_inputs"]

PI = math.pi
TWO_PI = 2.0 * math.pi

_C32 = [np.float32(c) for c in _COEF_RAD]
_PI32 = np.float32(math.pi)
_HALF_PI32 = np.float32(0.5 * math.pi)


def atan2_poly(y: F64, x: F64) -> F64:
    """atan2(y, x) [rad] of the float32-rounded inputs, within 3.3e-7 rad (measured), in float32 from ``+ − × ÷``
    only (the same bits in every decoder), returned as float64: the octant's
    ratio ``a = min(|x|, |y|) / max(|x|, |y|)``, ``atan a ≈ a·P(a²)`` (the coefficients of
    :mod:`shadowmatch.core.tiles.fastatan`, Horner from the highest), then ``π/2 − r`` where ``|y| > |x|``,
    ``π − r`` where ``x < 0``, ``−r`` where ``y < 0``; 0 where ``x = y = 0``."""
    x = np.asarray(x, dtype=np.float32)
    y = np.asarray(y, dtype=np.float32)
    ax = np.abs(x)
    ay = np.abs(y)
    mx = np.maximum(ax, ay)
    nonzero = mx != 0
    a = np.minimum(ax, ay) / np.where(nonzero, mx, np.float32(1))  # (0 / 0 stays 0)
    z = a * a
    c0, c1, c2, c3, c4, c5, c6, c7 = _C32
    r = z * c7  # Horner, in place: the same operations in the same order as c7·z + c6, …
    for c in (c6, c5, c4, c3, c2, c1):
        r += c
        r *= z
    r += c0
    r *= a
    r = np.where(ay > ax, _HALF_PI32 - r, r)  # (selects: much faster than ufuncs with ``where=`` masks in numpy 2)
    r = np.where(x < 0, _PI32 - r, r)
    r = np.where(y < 0, -r, r)
    out: F64 = np.where(nonzero, r, np.float32(0)).astype(np.float64)
    return out


def _wrap(d: F64, lo: float) -> F64:
    """``d`` wrapped into [lo, lo + 2π) by whole turns, one at a time (as the compiled and JS decoders do)."""
    hi = lo + TWO_PI
    while True:  # (one turn at most for every d the prediction wraps: one pass, then a check)
        d = np.where(d >= hi, d - TWO_PI, d)
        d = np.where(d < lo, d + TWO_PI, d)
        if len(d) == 0 or not (d.max() >= hi or d.min() < lo):
            return d


def _edge_terms(edges_q: F64, e: I64, px: F64, py: F64, pz: F64) -> tuple[F64, F64, F64, F64]:
    """Per run: the azimuths [rad] of the near and the far end of edge ``e`` (clockwise) and its line's ``α, β``
    (``tan el = α sin θ + β cos θ``) from (px, py, pz), all in quanta; zeros where ``e`` is open sky (−1)."""
    sky = e < 0
    cols = np.ascontiguousarray((edges_q if len(edges_q) else np.zeros((1, 6))).T)
    g = np.where(sky, 0, e)
    x1, y1, z1, x2, y2, z2 = (c.take(g) for c in cols)  # contiguous columns (a 2-D gather and strided views are slower)
    ax = x1 - px
    ay = y1 - py
    phi0 = atan2_poly(ax, ay)
    phi1 = atan2_poly(x2 - px, y2 - py)
    cw = _wrap(phi1 - phi0, -PI) >= 0.0
    ha = z1 - pz
    ex = x2 - x1
    ey = y2 - y1
    dz = z2 - z1
    cross = ax * ey - ay * ex
    flat = np.abs(cross) < 1e-12
    r = np.where(flat, 0.0, 1.0 / np.where(flat, 1.0, cross))
    al = (ha * ey - dz * ay) * r
    be = (dz * ax - ha * ex) * r
    off = sky | flat
    al[off] = 0.0
    be[off] = 0.0
    near = np.where(cw, phi0, phi1)
    far = np.where(cw, phi1, phi0)
    near[sky] = 0.0
    far[sky] = 0.0
    return near, far, al, be


def _predict(a: I64, b: I64, ta: tuple[F64, F64, F64, F64], tb: tuple[F64, F64, F64, F64], n_az: int) -> I64:
    """The predicted end (a bin index modulo ``n_az``) of each run of edge ``a`` (−1: open sky) followed by a run of
    ``b`` (``ta``, ``tb``: their :func:`_edge_terms`), from the two edges alone: the first bin centre past ``a``'s
    far end, or the first centre at or past ``b``'s near end where ``b`` is above ``a`` there, or the first centre
    past the angle where ``b``'s line rises above ``a``'s inside both spans. docs/tile-format.md §7 states the same
    steps."""
    inv = n_az / TWO_PI
    _, fa, aa, ab = ta
    nb, fb, ba, bb = tb
    end_a = np.floor(fa * inv - 0.5).astype(np.int64) + 1  # first centre past a's far end
    start_b = np.ceil(nb * inv - 0.5).astype(np.int64)  # first centre at or past b's near end
    s = _wrap(fa - nb, -PI)  # where a ends, from b's start
    chi = -atan2_poly(bb - ab, ba - aa)  # b's line rises through a's at chi
    c = _wrap(chi - nb, 0.0)
    span_b = _wrap(fb - nb, -PI)
    cross = np.floor(chi * inv - 0.5).astype(np.int64) + 1
    # the cases of docs/tile-format.md §7, step 3 then step 2, each overriding the ones before it
    pred = np.where((c < s) & (c <= span_b), cross, end_a)
    pred = np.where(c > PI, start_b, pred)
    pred = np.where(s < 0.0, end_a, pred)
    sky_a = a < 0
    sky_b = b < 0
    pred = np.where(sky_b, end_a, pred)
    pred = np.where(sky_a, start_b, pred)
    pred[sky_a & sky_b] = 0
    pred %= n_az
    return pred


def prediction_frame(east_m: F64, north_m: F64, points_per_side: int, quantum_m: float) -> F64:
    """The tile's prediction frame: ``(e0, n0, ce, cn, re, rn)`` in quanta, the affine map of grid (row, col) to
    the tile frame through the corner points (row-major ``east_m``/``north_m`` of all N² grid points). Any values
    make a valid tile; these make the predicted ends the true ones (within a few mm over a tile)."""
    k = points_per_side
    e = np.asarray(east_m, dtype=np.float64) / quantum_m
    n = np.asarray(north_m, dtype=np.float64) / quantum_m
    ne, sw = k - 1, (k - 1) * k
    return np.array([e[0], n[0], (e[ne] - e[0]) / (k - 1), (n[ne] - n[0]) / (k - 1),
                     (e[sw] - e[0]) / (k - 1), (n[sw] - n[0]) / (k - 1)], dtype=np.float64)


def frame_positions(frame: F64, point_index: I64, points_per_side: int) -> tuple[F64, F64]:
    """(east, north) in quanta of the grid points ``point_index`` (row-major) from a prediction frame."""
    row = (point_index // points_per_side).astype(np.float64)
    col = (point_index % points_per_side).astype(np.float64)
    e0, n0, ce, cn, re, rn = (float(v) for v in frame)
    return (e0 + col * ce) + row * re, (n0 + col * cn) + row * rn


def tile_inputs(tb: Any) -> tuple[F64, F64, F64, F64]:
    """(edges, east, north, height) in quanta, as a decoder of a format-2 tile predicts from them, for the tile's
    arrays ``tb`` (a :class:`~shadowmatch.core.tiles.tileformat.TileBoundaries` whose edges and heights are on the
    quantum grid, as decoded): the frame through the grid's corners, as the encoder stores it."""
    from shadowmatch.core.tiles.tiling import TileScheme

    q = tb.quantum_m
    _, _, e, n = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
    px, py = frame_positions(prediction_frame(e, n, tb.points_per_side, q), tb.point_index(), tb.points_per_side)
    pz = np.rint(tb.ground_h_m / q) + round(tb.height_above_ground_m / q)
    return np.rint(tb.edges_m / q), px, py, pz


def _pairs(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64, run_edges: I64, n_az: int) -> tuple[I64, I64]:
    """(the predicted end of every run but each point's last, those runs' indices)."""
    n_runs = len(run_edges)
    last = np.cumsum(run_counts) - 1
    keep = np.ones(n_runs, dtype=bool)
    keep[last[run_counts > 0]] = False
    idx = np.flatnonzero(keep)
    terms = _edge_terms(edges_q, run_edges, np.repeat(px, run_counts), np.repeat(py, run_counts),
                        np.repeat(pz, run_counts))  # once per run: a run's edge is the next pair's a
    # every pair of consecutive runs as views (those across two points are computed and dropped)
    ta = tuple(t[:-1] for t in terms)
    tb = tuple(t[1:] for t in terms)
    pred = _predict(run_edges[:-1], run_edges[1:], ta, tb, n_az)  # type: ignore[arg-type]
    return pred[idx], idx


def residuals(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64, run_lengths: I64, run_edges: I64,
              n_az: int) -> I64:
    """The encoder's side: per run except each point's last, its true end minus the predicted one modulo
    ``n_az``, in (−n_az/2, n_az/2], in run order (``n_runs − n_points`` values). Positions and heights per point,
    in quanta (:func:`frame_positions`). Compiled when numba is installed (the worker), else numpy: the same
    integers."""
    kernels = _compiled()
    if kernels is not None:
        res = np.empty(len(run_edges) - len(run_counts), dtype=np.int64)
        kernels.residuals(*_kernel_args(edges_q, px, py, pz, run_counts), np.ascontiguousarray(run_lengths, np.int64),
                          np.ascontiguousarray(run_edges, dtype=np.int64), int(n_az), res)
        return res
    return _residuals_numpy(edges_q, px, py, pz, run_counts, run_lengths, run_edges, n_az)


def _residuals_numpy(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64, run_lengths: I64, run_edges: I64,
                     n_az: int) -> I64:
    pred, idx = _pairs(edges_q, px, py, pz, run_counts, run_edges, n_az)
    starts = np.cumsum(run_counts) - run_counts
    ends = np.cumsum(run_lengths) - np.repeat(np.cumsum(run_lengths)[starts] - run_lengths[starts], run_counts)
    d = (ends[idx] - pred) % n_az
    out: I64 = np.where(d > n_az // 2, d - n_az, d)
    return out


def _lengths_numpy(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64, res: I64 | NDArray[np.int32],
                   run_edges: I64, n_az: int) -> I64:
    """The decoder's side in numpy: every run's end at once (each end depends on its two edges only)."""
    pred, idx = _pairs(edges_q, px, py, pz, run_counts, run_edges, n_az)
    ends = np.full(len(run_edges), n_az, dtype=np.int64)
    ends[idx] = (pred + res) % n_az
    starts = np.cumsum(run_counts) - run_counts
    prev = np.concatenate(([0], ends[:-1]))
    prev[starts] = 0
    out: I64 = ends - prev
    return out


def _import_kernels() -> Any:
    from shadowmatch.core.tiles import _runpredict_kernels as k  # ImportError without numba

    return k


def _compiled() -> Any:
    """The compiled kernels module, or None (numba missing, or ``SHADOWMATCH_DECODER=numpy``)."""
    return kernels(_import_kernels)


def _kernel_args(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64) -> tuple[Any, ...]:
    e = np.ascontiguousarray(edges_q, dtype=np.float64).reshape(-1, 6)
    return (e if len(e) else np.zeros((1, 6)), np.ascontiguousarray(px, dtype=np.float64),
            np.ascontiguousarray(py, dtype=np.float64), np.ascontiguousarray(pz, dtype=np.float64),
            np.ascontiguousarray(run_counts, dtype=np.int64))


def lengths_from_residuals(edges_q: F64, px: F64, py: F64, pz: F64, run_counts: I64,
                           res: I64 | NDArray[np.int32], run_edges: I64, n_az: int) -> I64:
    """The run lengths that a point's edge sequence and its residuals give (the inverse of :func:`residuals`):
    compiled when numba is installed, else numpy; the same integers either way. Lengths may come out < 1 or past
    ``n_az`` in a corrupt tile: the caller validates them."""
    kernels = _compiled()
    if kernels is None:
        return _lengths_numpy(edges_q, px, py, pz, run_counts, res, run_edges, n_az)
    out = np.empty(len(run_edges), dtype=np.int64)
    r = np.asarray(res)  # int32 (as the reader gives them) or int64, without a copy
    r = r if r.dtype in (np.int32, np.int64) and r.flags.c_contiguous else np.ascontiguousarray(r, dtype=np.int64)
    kernels.lengths(*_kernel_args(edges_q, px, py, pz, run_counts), r,
                    np.ascontiguousarray(run_edges, dtype=np.int64), int(n_az), out)
    result: I64 = out
    return result
