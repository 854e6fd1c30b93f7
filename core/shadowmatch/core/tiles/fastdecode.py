"""An optional compiled evaluation of a decoded tile's elevations and distances: numba, when it is installed.

The numpy decoder (:mod:`shadowmatch.core.tiles.tileformat`) evaluates a tile in whole-array passes: the run
coefficients (about 15 passes over the runs), then per bin a repeat, a multiply, a clamp and the arctangent
polynomial of :mod:`shadowmatch.core.tiles.fastatan`. On dense real tiles (Shinjuku: about 100 runs per boundary)
that is 150,000–200,000 boundaries/s on one core. This module does the same arithmetic compiled, in two passes
per boundary: per run, the coefficients α, β (one division) and ``tan el = α sin θ + β cos θ`` over the run's bins
in float64 (the two terms can cancel), rounded to float32; then per bin the arctangent in a loop with no branch
(selects only) and in float32, which the compiler runs on vector lanes (AVX2: eight bins at a time). It takes
``atan t`` for t ≤ 1 and ``90° − atan(1/t)`` above, with the polynomial of :mod:`shadowmatch.core.tiles.fastatan`
(2.4e-6° from the exact arctangent in exact arithmetic; float32 rounding adds up to about 1e-5°, so within the
vectors' 1e-4°). On Shinjuku's whole archive this is 1.5× one loop that branches per bin and evaluates in float64
(``benchmarks/build_speed.py`` prints each real archive's decode speed).

The distances take the same two passes: ``1 / d = γ sin θ + δ cos θ`` per run in float64, rounded to float32, then
``d = 1 / (1 / d)`` per bin with selects (+inf where ``1 / d`` ≤ 0: open sky, an edge behind), 1.4–1.7× the numpy
path's ``dist_m`` on the real archives here and closer to the exact distance (the numpy path forms ``1 / d`` in
float32).
Elevations seen from ``raise_m`` above the grid points (``DecodedTile.el_deg_raised``) subtract ``raise_m / d`` in
the first pass, from the same runs.

numba is not a dependency of the core: it comes with the worker (and so with the full install and the server
image). Without it, or with ``SHADOWMATCH_DECODER=numpy`` in the environment, :func:`el_deg` returns None and
the numpy path is used; both are tested against the shared vectors.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64

__all__ = ["available", "dist_m", "el_deg"]

_KERNEL: Any = None
_DIST_KERNEL: Any = None
_TRIED = False

# atan u ≈ u·Σ c_k u^(2k) on [−1, 1]: the coefficients of core/tiles/fastatan.py (radians), lowest first
_COEF = (0.99999934, -0.33329861, 0.19946564, -0.13908623, 0.0964218, -0.05591209, 0.0218628, -0.00405452)


def _compile() -> Any:
    from numba import njit

    # pass 2 runs in float32 (eight lanes of AVX2): its constants typed so, or numba would widen it to float64
    c0, c1, c2, c3, c4, c5, c6, c7 = (np.float32(c) for c in _COEF)
    to_deg = np.float32(180.0 / np.pi)
    one = np.float32(1.0)
    ninety = np.float32(90.0)
    zero = np.float32(0.0)
    inf = np.float32(np.inf)

    @njit(cache=True, fastmath=False, inline="always")
    def run_pass(px, py, z0, edges, count, run_lengths, run_edges, r, sin_c, cos_c, dist, raise_m, buf):  # type: ignore[no-untyped-def]  # pragma: no cover
        """Pass 1 over one point's ``count`` runs from run ``r``: per bin, tan el = α sin θ + β cos θ (at least 0;
        seen from ``raise_m`` higher, minus raise_m / d) or, with ``dist``, 1 / d = γ sin θ + δ cos θ, formed in
        float64 (the terms can cancel) and rounded into ``buf``. Returns the next point's first run."""
        n_az = sin_c.shape[0]
        k = 0
        for _ in range(count):
            e = run_edges[r]
            length = run_lengths[r]
            r += 1
            a = 0.0
            b = 0.0
            if e >= 0:
                ax = edges[e, 0] - px
                ay = edges[e, 1] - py
                ex = edges[e, 3] - edges[e, 0]
                ey = edges[e, 4] - edges[e, 1]
                cross = ax * ey - ay * ex
                if abs(cross) >= 1e-12:
                    inv = 1.0 / cross
                    g = ey * inv
                    d = -ex * inv
                    if dist:
                        a = g
                        b = d
                    else:
                        ha = edges[e, 2] - z0
                        dz = edges[e, 5] - edges[e, 2]
                        a = (ha * ey - dz * ay) * inv
                        b = (dz * ax - ha * ex) * inv
                        if raise_m != 0.0 and (g != 0.0 or d != 0.0):
                            end = min(k + length, n_az)
                            for j in range(k, end):  # tan el' = tan el − raise / d (1 / d > 0 only)
                                w = max(g * sin_c[j] + d * cos_c[j], 0.0)
                                buf[j] = max(a * sin_c[j] + b * cos_c[j] - raise_m * w, 0.0)
                            k += length
                            continue
            lo = 0.0 if not dist else -np.inf
            for j in range(k, min(k + length, n_az)):
                buf[j] = max(a * sin_c[j] + b * cos_c[j], lo)
            k += length
        return r

    @njit(cache=True, fastmath=False)
    def kernel(east, north, pz, edges, run_counts, run_lengths, run_edges, sin_c, cos_c, raise_m, out):  # type: ignore[no-untyped-def]  # pragma: no cover
        n_az = sin_c.shape[0]
        t_bin = np.empty(n_az, dtype=np.float32)  # one boundary's tan el per bin
        r = 0
        for p in range(east.shape[0]):
            r = run_pass(east[p], north[p], pz[p], edges, run_counts[p], run_lengths, run_edges, r, sin_c, cos_c,
                         False, raise_m, t_bin)
            row = out[p]
            for j in range(n_az):  # pass 2, per bin, no branch (selects): the compiler runs it on vector lanes
                t = t_bin[j]
                steep = t > one
                u = (one / t) if steep else t  # atan t = 90° − atan(1/t) above 45°; +inf gives u = 0, 90°
                z = u * u
                a = ((((((c7 * z + c6) * z + c5) * z + c4) * z + c3) * z + c2) * z + c1) * z + c0
                v = u * a * to_deg
                row[j] = (ninety - v) if steep else v
        return out

    @njit(cache=True, fastmath=False)
    def dist_kernel(east, north, pz, edges, run_counts, run_lengths, run_edges, sin_c, cos_c, raise_m, out):  # type: ignore[no-untyped-def]  # pragma: no cover
        n_az = sin_c.shape[0]
        w_bin = np.empty(n_az, dtype=np.float32)  # one boundary's 1 / d per bin
        r = 0
        for p in range(east.shape[0]):
            r = run_pass(east[p], north[p], 0.0, edges, run_counts[p], run_lengths, run_edges, r, sin_c, cos_c,
                         True, 0.0, w_bin)
            row = out[p]
            for j in range(n_az):  # pass 2, as the elevations': selects, vector lanes
                w = w_bin[j]
                row[j] = (one / w) if w > zero else inf  # open sky and edges behind: +inf
        return out

    return kernel, dist_kernel


def available() -> bool:
    """Whether the compiled path is on (numba importable, not turned off by ``SHADOWMATCH_DECODER=numpy``)."""
    global _KERNEL, _DIST_KERNEL, _TRIED
    if os.environ.get("SHADOWMATCH_DECODER", "").lower() == "numpy":
        return False
    if not _TRIED:
        _TRIED = True
        try:
            _KERNEL, _DIST_KERNEL = _compile()
        except ImportError:
            _KERNEL = _DIST_KERNEL = None
    return _KERNEL is not None


def el_deg(east_m: F64, north_m: F64, pz_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64,
           run_edges: I64, sin_c: F64, cos_c: F64, raise_m: float = 0.0) -> NDArray[np.float32] | None:
    """Elevations [deg] (n_points, n_az) float32 of a tile's runs (arguments as in
    :class:`shadowmatch.core.tiles.tileformat.TileBoundaries`, positions of its outdoor points in the tile frame,
    ``sin_c``/``cos_c`` of the bin centres), seen from ``raise_m`` [m] above ``pz_m`` by the same winning edges
    (``tan el' = tan el − raise_m / d``, as :meth:`DecodedTile.el_deg_raised`); or None when the compiled path is
    off."""
    return _evaluate(False, east_m, north_m, pz_m, edges_m, run_counts, run_lengths, run_edges, sin_c, cos_c, raise_m)


def dist_m(east_m: F64, north_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64, run_edges: I64,
           sin_c: F64, cos_c: F64) -> NDArray[np.float32] | None:
    """Horizontal distances [m] (n_points, n_az) float32 to each bin's boundary edge (+inf for open sky and where
    the edge's line lies behind), arguments as for :func:`el_deg`; or None when the compiled path is off."""
    return _evaluate(True, east_m, north_m, east_m, edges_m, run_counts, run_lengths, run_edges, sin_c, cos_c,
                     0.0)  # (heights do not matter here: any array of the points' length)


def _evaluate(dist: bool, east_m: F64, north_m: F64, pz_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64,
              run_edges: I64, sin_c: F64, cos_c: F64, raise_m: float) -> NDArray[np.float32] | None:
    """The compiled distance (``dist``) or elevation kernel over a tile's runs, into a new (n_points, n_az) float32
    array; None when the compiled path is off."""
    if not available():
        return None
    kernel = _DIST_KERNEL if dist else _KERNEL
    out = np.empty((len(east_m), len(sin_c)), dtype=np.float32)
    e = np.ascontiguousarray(edges_m, dtype=np.float64).reshape(-1, 6)
    result: NDArray[np.float32] = kernel(
        np.ascontiguousarray(east_m, dtype=np.float64), np.ascontiguousarray(north_m, dtype=np.float64),
        np.ascontiguousarray(pz_m, dtype=np.float64), e if len(e) else np.zeros((1, 6)),
        np.ascontiguousarray(run_counts, dtype=np.int64), np.ascontiguousarray(run_lengths, dtype=np.int64),
        np.ascontiguousarray(run_edges, dtype=np.int64), sin_c, cos_c, float(raise_m), out)
    return result
