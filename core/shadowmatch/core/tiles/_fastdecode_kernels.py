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
                    if raise_m != 0.0:  # (its own loop: the unraised one stays as short as it can)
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
