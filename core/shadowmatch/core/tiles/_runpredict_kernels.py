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

c0, c1, c2, c3, c4, c5, c6, c7 = (np.float32(c) for c in _COEF_RAD)  # the arctangent runs in float32
PI32 = np.float32(math.pi)
HALF_PI32 = np.float32(0.5 * math.pi)
ZERO32 = np.float32(0.0)
ONE32 = np.float32(1.0)
PI = math.pi
TWO_PI = 2.0 * math.pi
PAD = 16
"""The per-point loops run over the runs rounded up to a multiple of this (16 float32 lanes of AVX-512, two vectors
of AVX2), on zeroed or stale but finite scratch beyond the point's runs: no scalar remainder after the vector lanes
(a point has about 70 runs on Shinjuku, so a remainder of up to 15 scalar passes per loop was a large share). The
extra lanes' results are never read."""


@njit(cache=True, fastmath=False, inline="always")
def atan2_poly(y, x):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """runpredict.atan2_poly, with selects (no branch)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    a = min(ax, ay) / (mx if mx != ZERO32 else ONE32)
    z = a * a
    r = a * (((((((c7 * z + c6) * z + c5) * z + c4) * z + c3) * z + c2) * z + c1) * z + c0)
    r = HALF_PI32 - r if ay > ax else r
    r = PI32 - r if x < ZERO32 else r
    r = -r if y < ZERO32 else r
    return r if mx != ZERO32 else ZERO32


@njit(cache=True, fastmath=False, inline="always")
def wrap(d, lo):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """``d`` wrapped into [lo, lo + 2π): one turn at most, with selects (every ``d`` here lies within
    [lo − 2π, lo + 4π), where one turn is what the loop of runpredict._wrap takes too)."""
    d = d - TWO_PI if d >= lo + TWO_PI else d
    return d + TWO_PI if d < lo else d


@njit(cache=True, fastmath=False)
def _scratch(counts):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The per-point work arrays, zeroed (finite in the padding lanes) and sized for the point with the most runs
    rounded up to :data:`PAD`; the predicted ends in an array of their own (with them in a row of ``f`` and the
    selects of the last loop nested, the prediction took 1.05-1.10x the time on Shinjuku tiles)."""
    nmax = 1
    for p in range(counts.shape[0]):
        nmax = max(nmax, counts[p])
    nmax = (nmax + PAD - 1) // PAD * PAD
    f = np.zeros((11, nmax))  # g6 (6 rows), al, be, near, far, span
    e2 = np.zeros((2, nmax))  # end_far, start_near
    f32 = np.zeros((3, 3 * nmax), dtype=np.float32)  # yy, xx, ph
    return f, e2, f32, np.zeros(nmax, dtype=np.bool_), np.zeros(nmax)


@njit(cache=True, fastmath=False, inline="always")
def _predict_point(edges, x, y, z, ids, r, nr, inv, n_az, f, e2, f32, sky, pr):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The predicted ends of one point's runs but its last (``nr`` runs from run ``r``) into ``pr[:nr - 1]``,
    as whole numbers in float64, in [0, n_az) but for n_az < 4. Every loop but the gather runs over ``nr`` rounded
    up to :data:`PAD` (each endpoint and crossing block of ``yy``, ``xx``, ``ph`` that long)."""
    g6 = f[0:6]
    al = f[6]
    be = f[7]
    near = f[8]
    far = f[9]
    span = f[10]
    end_far = e2[0]
    start_near = e2[1]
    yy = f32[0]
    xx = f32[1]
    ph = f32[2]
    for i in range(nr):  # gather
        e = ids[r + i]
        g = max(e, 0)
        sky[i] = e < 0
        for c in range(6):
            g6[c, i] = edges[g, c]
    npd = (nr + PAD - 1) // PAD * PAD
    for i in range(npd):  # the edge vectors (endpoint 0 at [i], endpoint 1 at [npd + i]) and the lines
        ax = g6[0, i] - x
        ay = g6[1, i] - y
        ha = g6[2, i] - z
        ex = g6[3, i] - g6[0, i]
        ey = g6[4, i] - g6[1, i]
        dz = g6[5, i] - g6[2, i]
        cross = ax * ey - ay * ex
        ok = (not sky[i]) and abs(cross) >= 1e-12
        rr = 1.0 / (cross if ok else 1.0)
        yy[i] = np.float32(ax)
        xx[i] = np.float32(ay)
        yy[npd + i] = np.float32(g6[3, i] - x)
        xx[npd + i] = np.float32(g6[4, i] - y)
        al[i] = (ha * ey - dz * ay) * rr if ok else 0.0
        be[i] = (dz * ax - ha * ex) * rr if ok else 0.0
    m = 2 * npd
    for i in range(npd - 1):  # the pairs' crossings (at [2 npd + i]): b's line rises through a's at −atan2(Δβ, Δα)
        yy[m + i] = np.float32(be[i + 1] - be[i])
        xx[m + i] = np.float32(al[i + 1] - al[i])
    for i in range(m + npd):
        ph[i] = atan2_poly(yy[i], xx[i])
    for i in range(npd):  # each run's edge: near and far end (clockwise), its span, the bins they give
        a0 = np.float64(ph[i])
        a1 = np.float64(ph[npd + i])
        cw = wrap(a1 - a0, -PI) >= 0.0
        n0 = a0 if cw else a1
        f0 = a1 if cw else a0
        near[i] = n0
        far[i] = f0
        span[i] = wrap(f0 - n0, -PI)
        # whole numbers held in float64 (exact): the loops stay on vector lanes (AVX2 has no float64 → int64)
        end_far[i] = np.floor(f0 * inv - 0.5) + 1.0  # the first bin centre past the far end
        start_near[i] = np.ceil(n0 * inv - 0.5)  # the first at or past the near end
    for i in range(npd - 1):  # each run's predicted end, from its own two edges (no dependence between runs)
        nb = near[i + 1]
        end_a = end_far[i]
        start_b = start_near[i + 1]
        s = wrap(far[i] - nb, -PI)
        chi = -np.float64(ph[m + i])
        c = wrap(chi - nb, 0.0)
        cross_b = np.floor(chi * inv - 0.5) + 1.0
        sky_a = sky[i]
        sky_b = sky[i + 1]
        inside = (c < s) & (c <= span[i + 1])
        pred = cross_b if inside else end_a
        pred = start_b if c > PI else pred
        pred = end_a if (s < 0.0) | sky_b else pred
        pred = (0.0 if sky_b else start_b) if sky_a else pred
        pr[i] = pred + n_az if pred < 0.0 else pred  # pred >= −n_az/2 − 1: no integer division per run


@njit(cache=True, fastmath=False)
def lengths(edges, px, py, pz, counts, res, ids, n_az, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Run lengths from each point's edge sequence and residuals into ``out``. Per point: the runs' edges copied
    into contiguous columns, then loops with no branch and no gather (vector lanes): the edge vectors and lines,
    every arctangent (in float32), each run's predicted end; last the ends and their differences."""
    inv = n_az / TWO_PI
    f, e2, f32, sky, pr = _scratch(counts)
    small = n_az < 4
    nf = float(n_az)
    r = 0
    q = 0
    for p in range(counts.shape[0]):
        nr = counts[p]
        _predict_point(edges, px[p], py[p], pz[p], ids, r, nr, inv, n_az, f, e2, f32, sky, pr)
        if small:  # (a prediction may reach n_az only then)
            for i in range(nr - 1):
                pr[i] = pr[i] % nf
        for i in range(nr - 1):  # the ends, whole numbers in float64 (vector lanes), then their differences
            e = pr[i] + res[q + i]  # |res| <= n_az / 2 (checked by the reader): one turn at most
            e = e - nf if e >= nf else e
            pr[i] = e + nf if e < 0.0 else e
        q += nr - 1
        if nr > 1:
            out[r] = np.int64(pr[0])
            for i in range(1, nr - 1):
                out[r + i] = np.int64(pr[i] - pr[i - 1])
            out[r + nr - 1] = n_az - np.int64(pr[nr - 2])
        elif nr == 1:
            out[r] = n_az
        r += nr


@njit(cache=True, fastmath=False)
def residuals(edges, px, py, pz, counts, run_lengths, ids, n_az, out):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The encoder's side: per run but each point's last, (true end − predicted end) mod n_az taken into
    [−⌊(n_az − 1)/2⌋, ⌊n_az/2⌋], into ``out`` in run order."""
    inv = n_az / TWO_PI
    f, e2, f32, sky, pr = _scratch(counts)
    half = n_az // 2
    r = 0
    q = 0
    for p in range(counts.shape[0]):
        nr = counts[p]
        _predict_point(edges, px[p], py[p], pz[p], ids, r, nr, inv, n_az, f, e2, f32, sky, pr)
        end = 0
        for i in range(nr - 1):
            end += run_lengths[r + i]
            d = (end - np.int64(pr[i])) % n_az
            out[q] = d - n_az if d > half else d
            q += 1
        r += nr
