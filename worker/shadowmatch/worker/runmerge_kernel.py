"""The compiled part of :mod:`shadowmatch.worker.runmerge` (numba), in its own module so that the functions are
module-level (numba caches those on disk; closures are compiled again in every process) while ``runmerge`` itself
stays importable without numba (the CLI's parsers import its defaults)."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["merge"]


@njit(cache=True, inline="always")
def coef(edges, e, px, py, pz):  # pragma: no cover - compiled
    """(α, β, γ, δ) of edge ``e`` seen from (px, py, pz): the decoder's formula (core/tiles/fastdecode.py)."""
    ax = edges[e, 0] - px
    ay = edges[e, 1] - py
    ha = edges[e, 2] - pz
    ex = edges[e, 3] - edges[e, 0]
    ey = edges[e, 4] - edges[e, 1]
    dz = edges[e, 5] - edges[e, 2]
    cross = ax * ey - ay * ex
    if abs(cross) < 1e-12:
        return 0.0, 0.0, 0.0, 0.0
    r = 1.0 / cross  # one division (the decoder divides four times: the same values within an ulp or two)
    return (ha * ey - dz * ay) * r, (dz * ax - ha * ex) * r, ey * r, -ex * r


@njit(cache=True)
def merge(px, py, pz, pzq, edges, edges_q, run_counts, run_lengths, run_edges, sin_c, cos_c,
          tan_tol, dist_rel, window, snap, min_saving, out_lengths, out_edges, out_counts):  # pragma: no cover - compiled
    n_az = sin_c.shape[0]
    inf = np.inf
    f_lo = 1.0 / (1.0 + dist_rel)
    f_hi = 1.0 / (1.0 - dist_rel)
    b_edge = np.empty(n_az, dtype=np.int64)
    b_run = np.empty(n_az, dtype=np.int64)
    t_ex = np.empty(n_az)
    i_lo = np.empty(n_az)
    i_hi = np.empty(n_az)
    max_runs = 0
    for p in range(run_counts.shape[0]):
        max_runs = max(max_runs, run_counts[p])
    r_edge = np.empty(max_runs, dtype=np.int64)
    r_start = np.empty(max_runs + 1, dtype=np.int64)
    r0 = 0
    o = 0
    for p in range(run_counts.shape[0]):
        nr = run_counts[p]
        x = px[p]
        y = py[p]
        z = pz[p]
        zq = pzq[p]
        # the exact values at every bin centre: tan(el), and the tolerance interval of 1/d
        k = 0
        for i in range(nr):
            e = run_edges[r0 + i]
            r_edge[i] = e
            r_start[i] = k
            a = 0.0
            b = 0.0
            g = 0.0
            d = 0.0
            if e >= 0:
                a, b, g, d = coef(edges, e, x, y, z)
            for j in range(k, k + run_lengths[r0 + i]):
                b_edge[j] = e
                b_run[j] = i
                if e >= 0:
                    t_ex[j] = max(a * sin_c[j] + b * cos_c[j], 0.0)
                    inv = g * sin_c[j] + d * cos_c[j]
                    if inv > 0.0:  # d·(1 ± rel) ⇔ 1/d ∈ [inv/(1+rel), inv/(1−rel)]
                        i_lo[j] = inv * f_lo
                        i_hi[j] = inv * f_hi
                    else:  # degenerate (the exact decoded distance is +inf): only the exact edge will do
                        i_lo[j] = inf
                        i_hi[j] = -inf
            k += run_lengths[r0 + i]
        r_start[nr] = n_az
        # greedy max-reach cover
        k = 0
        cnt = 0
        while k < n_az:
            i0 = b_run[k]
            if b_edge[k] < 0:  # open sky stays exactly as it is
                out_edges[o] = -1
                out_lengths[o] = r_start[i0 + 1] - k
                k = r_start[i0 + 1]
                o += 1
                cnt += 1
                continue
            best_e = b_edge[k]
            best_reach = r_start[i0 + 1]  # the exact edge reaches at least the end of its run
            for i in range(i0, min(nr, i0 + window + 1)):
                c = r_edge[i]
                if c < 0:
                    continue
                seen = False
                for i2 in range(i0, i):  # an edge that wins several of these runs is scanned once
                    if r_edge[i2] == c:
                        seen = True
                        break
                if seen:
                    continue
                a, b, g, d = coef(edges_q, c, x, y, zq)
                j = k
                while j < n_az:
                    ej = b_edge[j]
                    if ej < 0:
                        break
                    if ej != c:
                        # |atan t − atan te| ≤ tol ⇔ |t − te| ≤ tan(tol)·(1 + t·te) for t, te ≥ 0: no division
                        t = max(a * sin_c[j] + b * cos_c[j], 0.0)
                        te = t_ex[j]
                        if abs(t - te) > tan_tol * (1.0 + t * te):
                            break
                        inv = g * sin_c[j] + d * cos_c[j]
                        if inv < i_lo[j] or inv > i_hi[j]:
                            break
                    j += 1
                if snap and j < n_az and b_run[j] > i0:  # to the start of the exact run that j is in
                    j = r_start[b_run[j]]
                if j > best_reach:
                    best_reach = j
                    best_e = c
            out_edges[o] = best_e
            out_lengths[o] = best_reach - k
            o += 1
            cnt += 1
            k = best_reach
        if cnt > nr - min_saving:  # nothing merged here: the exact runs (whose structure the neighbours share, for zstd)
            o -= cnt
            for i in range(nr):
                out_edges[o] = r_edge[i]
                out_lengths[o] = r_start[i + 1] - r_start[i]
                o += 1
            cnt = nr
        out_counts[p] = cnt
        r0 += nr
    return o
