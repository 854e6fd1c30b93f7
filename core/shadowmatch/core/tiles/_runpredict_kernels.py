"""The compiled run-end prediction of :mod:`shadowmatch.core.tiles.runpredict` (imported only by it, and only when
numba is installed). The same operations in the same order as the numpy functions there, so that both give the
same integers to the bit (numba compiles without fastmath: no fused multiply-add, no reassociation). Per point,
three loops: the runs' edge vectors and lines (gathers), every arctangent in one loop with selects only (vector
lanes), then each run's end, which depends on its own two edges only."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shadowmatch.core.tiles.fastatan import _COEF_RAD

c0, c1, c2, c3, c4, c5, c6, c7 = _COEF_RAD
PI = math.pi
TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi


@njit(cache=True, fastmath=False, inline="always")
def atan2_poly(y, x):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """runpredict.atan2_poly, with selects (no branch)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    a = min(ax, ay) / (mx if mx != 0.0 else 1.0)
    z = a * a
    r = a * (((((((c7 * z + c6) * z + c5) * z + c4) * z + c3) * z + c2) * z + c1) * z + c0)
    r = HALF_PI - r if ay > ax else r
    r = PI - r if x < 0.0 else r
    r = -r if y < 0.0 else r
    return r if mx != 0.0 else 0.0


@njit(cache=True, fastmath=False, inline="always")
def wrap(d, lo):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """``d`` wrapped into [lo, lo + 2π): one turn at most, with selects (every ``d`` here lies within
    [lo − 2π, lo + 4π), where one turn is what the loop of runpredict._wrap takes too)."""
    d = d - TWO_PI if d >= lo + TWO_PI else d
    return d + TWO_PI if d < lo else d


@njit(cache=True, fastmath=False)
def lengths(edges, px, py, pz, counts, res, ids, n_az, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Run lengths from each point's edge sequence and residuals into ``out``."""
    inv = n_az / TWO_PI
    nmax = 1
    for p in range(counts.shape[0]):
        nmax = max(nmax, counts[p])
    yy = np.empty(3 * nmax)
    xx = np.empty(3 * nmax)
    ph = np.empty(3 * nmax)
    al = np.empty(nmax)
    be = np.empty(nmax)
    pr = np.empty(nmax, dtype=np.int64)
    r = 0
    q = 0
    for p in range(counts.shape[0]):
        x = px[p]
        y = py[p]
        z = pz[p]
        nr = counts[p]
        for i in range(nr):  # the edge vectors and the line of every run's edge
            e = ids[r + i]
            g = max(e, 0)
            ax = edges[g, 0] - x
            ay = edges[g, 1] - y
            ha = edges[g, 2] - z
            ex = edges[g, 3] - edges[g, 0]
            ey = edges[g, 4] - edges[g, 1]
            dz = edges[g, 5] - edges[g, 2]
            cross = ax * ey - ay * ex
            ok = e >= 0 and abs(cross) >= 1e-12
            rr = 1.0 / (cross if ok else 1.0)
            yy[2 * i] = ax
            xx[2 * i] = ay
            yy[2 * i + 1] = edges[g, 3] - x
            xx[2 * i + 1] = edges[g, 4] - y
            al[i] = (ha * ey - dz * ay) * rr if ok else 0.0
            be[i] = (dz * ax - ha * ex) * rr if ok else 0.0
        m = 2 * nr
        for i in range(nr - 1):  # the pairs' crossings: b's line rises through a's at −atan2(Δβ, Δα)
            yy[m + i] = be[i + 1] - be[i]
            xx[m + i] = al[i + 1] - al[i]
        for i in range(m + nr - 1):
            ph[i] = atan2_poly(yy[i], xx[i])
        for i in range(nr - 1):  # each run's predicted end, from its own two edges (no dependence between runs)
            a = ids[r + i]
            b = ids[r + i + 1]
            a0 = ph[2 * i]
            a1 = ph[2 * i + 1]
            fa = a1 if wrap(a1 - a0, -PI) >= 0.0 else a0  # a's far end (clockwise)
            b0 = ph[2 * i + 2]
            b1 = ph[2 * i + 3]
            cwb = wrap(b1 - b0, -PI) >= 0.0
            nb = b0 if cwb else b1  # b's near end
            fb = b1 if cwb else b0
            end_a = math.floor(fa * inv - 0.5) + 1  # the first bin centre past a's far end
            start_b = math.ceil(nb * inv - 0.5)  # the first at or past b's near end
            s = wrap(fa - nb, -PI)
            chi = -ph[m + i]
            c = wrap(chi - nb, 0.0)
            cross_b = math.floor(chi * inv - 0.5) + 1
            both = end_a if s < 0.0 else (start_b if c > PI else (
                cross_b if (c < s and c <= wrap(fb - nb, -PI)) else end_a))
            pred = (0 if b < 0 else start_b) if a < 0 else (end_a if b < 0 else both)
            pr[i] = pred + n_az if pred < 0 else pred  # pred >= −n_az/2 − 1: no integer division per run
        prev = 0
        for i in range(nr - 1):
            pred = pr[i]
            if pred >= n_az or pred < 0:  # (never for n_az >= 4)
                pred %= n_az
            end = pred + res[q]  # |res| <= n_az / 2 (checked by the reader): one turn at most
            end = end - n_az if end >= n_az else (end + n_az if end < 0 else end)
            q += 1
            out[r + i] = end - prev
            prev = end
        if nr > 0:
            out[r + nr - 1] = n_az - prev
        r += nr
