"""The numba kernels of :mod:`shadowmatch.core.tiles.fastdecode` (imported only by it, and only when numba is
installed: the core does not depend on numba). Module-level functions, so that numba's on-disk cache
(``cache=True``) finds them again in the next process; nested in a function, each process compiled them anew
(about 1.7 s before the first decode)."""

from __future__ import annotations

import numpy as np
from numba import njit

from shadowmatch.core.tiles.fastatan import _COEF_RAD

# pass 2 runs in float32 (eight lanes of AVX2): its constants typed so, or numba would widen it to float64
c0, c1, c2, c3, c4, c5, c6, c7 = (np.float32(c) for c in _COEF_RAD)  # atan u ≈ u·Σ c_k u^(2k), lowest first
to_deg = np.float32(180.0 / np.pi)
one = np.float32(1.0)
ninety = np.float32(90.0)
zero = np.float32(0.0)
inf = np.float32(np.inf)


@njit(cache=True, fastmath=False, inline="always")
def run_coefficients(px, py, z0, edges, count, run_edges, r, dist, raised, ca, cb, cg, cd):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The ``count`` runs from run ``r`` of one point: tan el = α sin θ + β cos θ into ``ca``, ``cb`` and, with
    ``dist`` or ``raised``, 1 / d = γ sin θ + δ cos θ into ``cg``, ``cd``; all 0 for open sky and for an edge whose
    line passes through the point. With ``dist`` the elevation's pair is not computed."""
    for i in range(count):
        e = run_edges[r + i]
        a = 0.0
        b = 0.0
        g = 0.0
        d = 0.0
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
                if not dist:
                    ha = edges[e, 2] - z0
                    dz = edges[e, 5] - edges[e, 2]
                    a = (ha * ey - dz * ay) * inv
                    b = (dz * ax - ha * ex) * inv
        ca[i] = a
        cb[i] = b
        if dist or raised:
            cg[i] = g
            cd[i] = d


@njit(cache=True, fastmath=False, inline="always")
def mark_starts(count, run_lengths, r, n_az, mark):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Adds 1 to ``mark`` at each of the ``count`` runs' first bins (clamped into [0, n_az]), so that the running
    sum of ``mark`` over the bins is each bin's run index: the bin loops then have no branch at a run's end,
    which real LoD2 tiles (most runs one or two bins long) mispredicted at almost every run."""
    k = 0
    for i in range(count):
        mark[min(max(k, 0), n_az)] += 1
        k += run_lengths[r + i]


@njit(cache=True, fastmath=False)
def _scratch(run_counts, n_az):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Per-run coefficient arrays sized for the point with the most runs, the run-start marks (n_az + 1, zero)."""
    nmax = 1
    for p in range(run_counts.shape[0]):
        nmax = max(nmax, run_counts[p])
    return np.empty((4, nmax)), np.zeros(n_az + 1, dtype=np.int64)


@njit(cache=True, fastmath=False)
def kernel(east, north, pz, edges, run_counts, run_lengths, run_edges, sin_c, cos_c, raise_m, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Elevations [deg] into ``out`` (n_points, n_az) float32. Per point: each run's coefficients, then per bin
    tan el = α sin θ + β cos θ of the bin's run (at least 0; seen from ``raise_m`` higher, minus raise_m / d) in
    float64, rounded to float32, then the arctangent per bin with selects only (vector lanes)."""
    n_az = sin_c.shape[0]
    t_bin = np.empty(n_az, dtype=np.float32)  # one boundary's tan el per bin
    c, mark = _scratch(run_counts, n_az)
    ca = c[0]
    cb = c[1]
    cg = c[2]
    cd = c[3]
    raised = raise_m != 0.0
    r = 0
    for p in range(east.shape[0]):
        nr = run_counts[p]
        run_coefficients(east[p], north[p], pz[p], edges, nr, run_edges, r, False, raised, ca, cb, cg, cd)
        mark_starts(nr, run_lengths, r, n_az, mark)
        r += nr
        s = -1
        if raised:  # (its own loop: the unraised one stays as short as it can)
            for j in range(n_az):  # tan el' = tan el − raise / d (1 / d > 0 only)
                s += mark[j]
                mark[j] = 0
                w = max(cg[s] * sin_c[j] + cd[s] * cos_c[j], 0.0)
                t_bin[j] = max(ca[s] * sin_c[j] + cb[s] * cos_c[j] - raise_m * w, 0.0)
        else:
            for j in range(n_az):
                s += mark[j]
                mark[j] = 0
                t_bin[j] = max(ca[s] * sin_c[j] + cb[s] * cos_c[j], 0.0)
        mark[n_az] = 0
        row = out[p]
        for j in range(n_az):  # per bin, no branch (selects): the compiler runs it on vector lanes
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
    """Horizontal distances [m] into ``out`` (n_points, n_az) float32: per bin 1 / d = γ sin θ + δ cos θ of the
    bin's run in float64, rounded to float32, then d = 1 / (1 / d) with selects (+inf for open sky and edges
    behind)."""
    n_az = sin_c.shape[0]
    w_bin = np.empty(n_az, dtype=np.float32)  # one boundary's 1 / d per bin
    c, mark = _scratch(run_counts, n_az)
    cg = c[2]
    cd = c[3]
    r = 0
    for p in range(east.shape[0]):
        nr = run_counts[p]
        run_coefficients(east[p], north[p], 0.0, edges, nr, run_edges, r, True, False, c[0], c[1], cg, cd)
        mark_starts(nr, run_lengths, r, n_az, mark)
        r += nr
        s = -1
        for j in range(n_az):
            s += mark[j]
            mark[j] = 0
            w_bin[j] = cg[s] * sin_c[j] + cd[s] * cos_c[j]
        mark[n_az] = 0
        row = out[p]
        for j in range(n_az):  # as the elevations': selects, vector lanes
            w = w_bin[j]
            row[j] = (one / w) if w > zero else inf  # open sky and edges behind: +inf
    return out
