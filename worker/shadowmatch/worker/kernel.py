"""The skymask kernel (numba): for each point, the edge seen highest at every bin-centre azimuth.

:func:`project_points` takes points and edges in one frame (the tile frame) and the edges sorted
into the two-level grid of :func:`shadowmatch.worker.skymask._grid_index`; the driver
:func:`shadowmatch.worker.skymask.skymask` prepares both. Per point and edge:

1. **Silhouette test (exact).** Edges entirely below the point are skipped, and so are edges whose two
   faces lie on opposite sides of the plane through the point and the edge (the normals of
   :mod:`shadowmatch.worker.edgesets`).
2. **Projection.** Endpoint azimuths by a fast atan2 (error < 2.1e-4 rad) widened by ``FAST_EPS``;
   the first and last bin of the span are then trimmed with the exact ray–segment test of the
   reference (:func:`shadowmatch.core.edges.brute_force_bin_edges`), so the bins an edge covers are
   exactly those whose centre ray meets it. Per bin: tan(el) = α sin θ + β cos θ, keeping the highest
   and its edge.
3. **Culls (exact, conservative).** Blocks, and cells within a block, are visited in order of distance
   from the tile centre (near first, so the boundary rises early). A block or cell is skipped when its
   upper bound ``(z_max − z_P)/(D − r)`` does not exceed the current boundary anywhere in its angular
   span ``φ ± asin(r/D)`` (spans under 32 bins are checked bin by bin, wider ones against per-sector
   minima of the boundary, ``SECTOR`` bins per sector); an edge is skipped the same way with its own
   bound (highest end over nearest distance); the visit stops when no remaining block can beat the
   lowest current bin. Every bound carries a relative slack (``BOUND_SLACK``) against rounding, so the
   culls only skip edges that cannot strictly beat the boundary: culling on and off give
   bit-identical winners (the visiting order is the same either way).

One thread (parallelism is over tiles); every helper is ``inline="always"`` so the compiled loop is
one function. Helpers that take the boundary arrays cost time in the innermost (per edge, per bin)
loop, so the per-bin update stays in :func:`project_points` (docs/worker.md, "Named parts, same speed").
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BOUND_SLACK", "FAST_EPS", "SECTOR", "project_points"]

try:  # numba is a worker dependency; the pure-python fallback keeps the module importable without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(f):  # type: ignore[no-untyped-def]
            return f
        return wrap(args[0]) if args and callable(args[0]) else wrap


@njit(cache=True)
def _cull_min(best):  # pragma: no cover - compiled
    m = best[0]
    for k in range(1, best.shape[0]):
        m = min(m, best[k])
    return m


SECTOR = 8
"""Bins per sector: the culls compare bounds against per-sector minima of the current boundary
(spans shorter than 4 sectors are checked bin by bin, which is both cheaper and tighter)."""

BOUND_SLACK = 1.0 + 1e-9
"""Relative slack on every cull's upper bound, so that rounding in a bound (computed by other
formulas than the projection) can never drop an edge the projection would let win: culling on and
off give bit-identical winners."""


@njit(cache=True, inline="always")
def _sec_min(best, sec_min, dirty, q, n_az):  # pragma: no cover - compiled
    """The minimum of ``best`` over sector ``q`` (recomputed only when the sector changed)."""
    if dirty[q]:
        m = 1e300
        for k in range(q * SECTOR, min(n_az, (q + 1) * SECTOR)):
            if best[k] < m:
                m = best[k]
        sec_min[q] = m
        dirty[q] = False
    return sec_min[q]


@njit(cache=True, inline="always")
def _span_may_beat(k0, k1, ub, best, sec_min, dirty, n_az):  # pragma: no cover - compiled
    """True if some bin k0..k1 (wrapping) has a boundary below ``ub``."""
    if k1 - k0 < 4 * SECTOR:
        kk = k0 % n_az
        if kk < 0:
            kk += n_az
        for _ in range(k1 - k0 + 1):
            if best[kk] < ub:
                return True
            kk += 1
            if kk == n_az:
                kk = 0
        return False
    n_sec = sec_min.shape[0]
    kk = k0 % n_az
    if kk < 0:
        kk += n_az
    q = kk // SECTOR
    n_q = (k1 - k0 + (kk % SECTOR)) // SECTOR + 1
    if n_az % SECTOR:
        n_q += 1  # a short last sector: wrapping past it can touch one sector more
    if n_q > n_sec:
        n_q = n_sec
    for _ in range(n_q):
        if _sec_min(best, sec_min, dirty, q, n_az) < ub:
            return True
        q += 1
        if q == n_sec:
            q = 0
    return False


@njit(cache=True, inline="always")
def _fast_atan2(y, x):  # pragma: no cover - compiled
    """atan2(y, x) [rad] to within 2.1e-4 rad (used with a margin and exact trimming)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    if mx == 0.0:
        return 0.0
    a = min(ax, ay) / mx
    s = a * a
    r = ((-0.0464964749 * s + 0.15931422) * s - 0.327622764) * s * a + a
    if ay > ax:
        r = 0.5 * math.pi - r
    if x < 0.0:
        r = math.pi - r
    if y < 0.0:
        r = -r
    return r


FAST_EPS = 5e-4
"""Margin [rad] around approximate azimuths; the approximation's error is below 2.1e-4 rad."""


@njit(cache=True, inline="always")
def _ray_meets(k, n_az, sin_c, cos_c, ax, ay, ex, ey, cross):  # pragma: no cover - compiled
    """Does the ray at bin k's centre meet the segment a + s·e (s in [0, 1]) at d > 0? (as in
    :func:`shadowmatch.core.edges.brute_force_bin_edges`)"""
    kk = k % n_az
    if kk < 0:
        kk += n_az
    ux = sin_c[kk]
    uy = cos_c[kk]
    uxe = ux * ey - uy * ex
    if abs(uxe) <= 1e-12:
        return False
    d = cross / uxe
    sp = (ax * uy - ay * ux) / uxe
    return d > 1e-9 and sp >= 0.0 and sp <= 1.0


@njit(cache=True, inline="always")
def _may_beat(x0, y0, z0, cx, cy, r, zmax, best, sec_min, dirty, n_az, step):  # pragma: no cover - compiled
    """False only if nothing within the circle (cx, cy, r) up to height zmax can beat the boundary."""
    zc = zmax - z0
    if zc <= 0.0:
        return False
    dx = cx - x0
    dy = cy - y0
    d2 = dx * dx + dy * dy
    if d2 <= (2.0 * r) * (2.0 * r) + 1e-6:
        return True  # near: just process it
    dd = math.sqrt(d2)
    ub = zc / (dd - r) * BOUND_SLACK
    # half-width: asin(r/d) <= atan(r / sqrt(d² − r²)) <= r / sqrt(d² − r²); plus margin for the fast atan2
    half = r / math.sqrt(d2 - r * r) + FAST_EPS
    phic = _fast_atan2(dx, dy)
    k0 = math.ceil((phic - half) / step - 0.5)
    k1 = math.floor((phic + half) / step - 0.5)
    if k1 < k0:
        return False
    return _span_may_beat(k0, k1, ub, best, sec_min, dirty, n_az)


@njit(cache=True, inline="always")
def _reset(best, idx, sec_min, dirty):  # pragma: no cover - compiled
    """Open sky in every bin: the boundary before the first edge."""
    for k in range(best.shape[0]):
        best[k] = 0.0
        idx[k] = -1
    for q in range(sec_min.shape[0]):
        sec_min[q] = 0.0
        dirty[q] = False


@njit(cache=True, inline="always")
def _grazes(N1, N2, e, ax, ay, ha):  # pragma: no cover - compiled
    """Silhouette test: do edge e's two faces lie on the same side of the plane through the point and
    the edge? (A − P = (ax, ay, ha); see :mod:`shadowmatch.worker.edgesets`.)"""
    s1 = N1[e, 0] * ax + N1[e, 1] * ay + N1[e, 2] * ha
    s2 = N2[e, 0] * ax + N2[e, 1] * ay + N2[e, 2] * ha
    return not s1 * s2 < 0.0


@njit(cache=True, inline="always")
def _bin_span(ax, ay, bx, by, fast, eps, step):  # pragma: no cover - compiled
    """The bins k0..k1 whose centre azimuth lies within the azimuths of A and B seen from the point
    (A − P = (ax, ay), B − P = (bx, by)), widened by ``eps`` [rad]: unwrapped (k0 may be negative, k1
    beyond n_az; callers walk them modulo n_az), k1 < k0 if none."""
    if fast:
        pa = _fast_atan2(ax, ay)
        pb = _fast_atan2(bx, by)
    else:
        pa = math.atan2(ax, ay)
        pb = math.atan2(bx, by)
    dphi = pb - pa
    if dphi > math.pi:
        dphi -= 2.0 * math.pi
    elif dphi < -math.pi:
        dphi += 2.0 * math.pi
    if dphi < 0.0:
        lo = pb
        span = -dphi
    else:
        lo = pa
        span = dphi
    return math.ceil((lo - eps) / step - 0.5), math.floor((lo + span + eps) / step - 0.5)


@njit(cache=True, inline="always")
def _edge_bound(ax, ay, ex, ey, ha, hb):  # pragma: no cover - compiled
    """Upper bound of the tan(el) of the segment A→B seen from the point (A − P = (ax, ay, ha), B − A =
    (ex, ey, ·), B's height hb): its highest end over its nearest distance, with ``BOUND_SLACK``; inf
    when it passes within 1 nm of the point."""
    ee = ex * ex + ey * ey
    tt = min(1.0, max(0.0, -(ax * ex + ay * ey) / ee))
    qx = ax + tt * ex
    qy = ay + tt * ey
    dmin = math.sqrt(qx * qx + qy * qy)
    if not dmin > 1e-9:
        return math.inf
    return max(ha, hb) / dmin * BOUND_SLACK


@njit(cache=True, inline="always")
def _winner_values(p, x0, y0, E, best, idx, sin_c, cos_c, out_el, out_dist):  # pragma: no cover - compiled
    """Elevation [deg] and horizontal distance [m] of point p's winners (open sky: 0 and inf)."""
    for k in range(best.shape[0]):
        e = idx[k]
        if e < 0:
            out_el[p, k] = 0.0
            out_dist[p, k] = np.inf
            continue
        out_el[p, k] = math.degrees(math.atan(best[k]))
        ax = E[e, 0] - x0
        ay = E[e, 1] - y0
        ex = E[e, 3] - E[e, 0]
        ey = E[e, 4] - E[e, 1]
        cross = ax * ey - ay * ex
        g = (ey * sin_c[k] - ex * cos_c[k]) / cross
        out_dist[p, k] = 1.0 / g if g > 0.0 else np.inf


@njit(cache=True)
def project_points(  # pragma: no cover - compiled
    px, py, pz, E, N1, N2, always,
    cell_start, cell_cx, cell_cy, cell_r, cell_zmax,
    blk_start, blk_cx, blk_cy, blk_r, blk_zmax, blk_dc,
    n_az, sin_c, cos_c, out_idx, out_el, out_dist, use_cull, want_values, stats,
):
    """The boundary of every point (``px``, ``py``, ``pz``): winning edge per bin into ``out_idx``
    and, with ``want_values``, elevation and distance into ``out_el``, ``out_dist``.

    Edges ``E`` (E, 6) with normals ``N1``, ``N2`` and ``always`` sorted by cell, cells by block
    (``cell_start``, ``blk_start``: first edge of each cell, first cell of each block), with each cell's
    and block's bounding circle and top (``*_cx``, ``*_cy``, ``*_r``, ``*_zmax``) and each block's
    centre distance ``blk_dc``; ``sin_c``, ``cos_c`` of the bin-centre azimuths. ``stats`` counts the
    work (:data:`shadowmatch.worker.skymask.STAT_NAMES`).
    """
    step = 2.0 * math.pi / n_az
    # Fast azimuths (error < 2.1e-4 rad) with exact trimming, unless bins are too fine for it.
    fast = step > 20.0 * FAST_EPS
    eps = FAST_EPS if fast else 0.0
    n_blk = blk_cx.shape[0]
    zmax_all = -1e300
    rmax = 0.0
    for b in range(n_blk):
        if blk_zmax[b] > zmax_all:
            zmax_all = blk_zmax[b]
        if blk_r[b] > rmax:
            rmax = blk_r[b]
    best = np.zeros(n_az)
    idx = np.full(n_az, -1, np.int64)
    n_sec = (n_az + SECTOR - 1) // SECTOR
    sec_min = np.zeros(n_sec)
    dirty = np.zeros(n_sec, np.bool_)
    for p in range(px.shape[0]):
        x0 = px[p]
        y0 = py[p]
        z0 = pz[p]
        rho = math.sqrt(x0 * x0 + y0 * y0)
        _reset(best, idx, sec_min, dirty)
        min_best = 0.0
        changed = False
        for b in range(n_blk):
            if use_cull:
                # Stop: no remaining block (sorted by centre distance) can beat the lowest bin.
                dlow = blk_dc[b] - rho - rmax
                if dlow > 0.0:
                    if changed:
                        min_best = _cull_min(best)
                        changed = False
                    if (zmax_all - z0) * BOUND_SLACK <= min_best * dlow:
                        break
                stats[0] += 1
                if not _may_beat(x0, y0, z0, blk_cx[b], blk_cy[b], blk_r[b], blk_zmax[b],
                                 best, sec_min, dirty, n_az, step):
                    continue
            for c in range(blk_start[b], blk_start[b + 1]):
                if use_cull:
                    stats[1] += 1
                    if not _may_beat(x0, y0, z0, cell_cx[c], cell_cy[c], cell_r[c], cell_zmax[c],
                                     best, sec_min, dirty, n_az, step):
                        continue
                stats[2] += cell_start[c + 1] - cell_start[c]
                for e in range(cell_start[c], cell_start[c + 1]):
                    ax = E[e, 0] - x0
                    ay = E[e, 1] - y0
                    ha = E[e, 2] - z0
                    bx = E[e, 3] - x0
                    by = E[e, 4] - y0
                    hb = E[e, 5] - z0
                    if ha <= 0.0 and hb <= 0.0:
                        continue  # entirely below the point
                    if not always[e] and not _grazes(N1, N2, e, ax, ay, ha):
                        continue
                    ex = bx - ax
                    ey = by - ay
                    dz = hb - ha
                    cross = ax * ey - ay * ex
                    if abs(cross) <= 1e-12 * (ex * ex + ey * ey):
                        continue  # the edge's line passes through the point: seen edge-on
                    stats[3] += 1
                    k0, k1 = _bin_span(ax, ay, bx, by, fast, eps, step)
                    if fast:
                        # The approximate angles widened the range by eps: trim each end exactly
                        # (the ray at the bin centre must meet the segment: d > 0 and 0 <= s <= 1).
                        if k1 >= k0 and not _ray_meets(k0, n_az, sin_c, cos_c, ax, ay, ex, ey, cross):
                            k0 += 1
                        if k1 >= k0 and not _ray_meets(k1, n_az, sin_c, cos_c, ax, ay, ex, ey, cross):
                            k1 -= 1
                    if k1 < k0:
                        continue
                    if use_cull and k1 - k0 >= SECTOR:  # wide: worth its own cull
                        ub = _edge_bound(ax, ay, ex, ey, ha, hb)
                        if ub < math.inf and not _span_may_beat(k0, k1, ub, best, sec_min, dirty, n_az):
                            continue
                    inv = 1.0 / cross
                    alpha = (ha * ey - dz * ay) * inv
                    beta = (dz * ax - ha * ex) * inv
                    stats[4] += 1
                    stats[5] += k1 - k0 + 1
                    # Every bin of the span takes the edge where its tan(el) = α sin θ + β cos θ is higher.
                    # (Inline: a helper taking the boundary arrays costs 5-10 % here.)
                    kk = k0 % n_az
                    if kk < 0:
                        kk += n_az
                    for _ in range(k1 - k0 + 1):
                        t = alpha * sin_c[kk] + beta * cos_c[kk]
                        if t > best[kk]:
                            best[kk] = t
                            idx[kk] = e
                            dirty[kk // SECTOR] = True
                            changed = True
                        kk += 1
                        if kk == n_az:
                            kk = 0
        for k in range(n_az):
            out_idx[p, k] = idx[k]
        if want_values:
            _winner_values(p, x0, y0, E, best, idx, sin_c, cos_c, out_el, out_dist)
