"""The skymask kernel (numba): for each point, the edge seen highest at every bin-centre azimuth.

:func:`project_points` takes points and edges in one frame (the tile frame) and the edges sorted
into the two-level grid of :func:`shadowmatch.worker.skymask._grid_index`; the driver
:func:`shadowmatch.worker.skymask.skymask` prepares both. Per point and edge:

1. **Silhouette test (exact).** Edges entirely below the point are skipped, and so are edges whose two
   faces lie on opposite sides of the plane through the point and the edge (the normals of
   :mod:`shadowmatch.worker.edgesets`).
2. **Projection.** Endpoint azimuths by a fast atan2 (error < 2.1e-4 rad) widened by ``FAST_EPS``;
   the first and last bin of the span are then trimmed with the exact ray–segment test of the
   reference (:func:`shadowmatch.core.tiles.edges.brute_force_bin_edges`), so the bins an edge covers are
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


@njit(cache=True, inline="always")
def _wrap(k, n_az):  # pragma: no cover - compiled
    """k modulo n_az for the unwrapped bin numbers of a span (within a few n_az of the range): no integer
    division (a 64-bit modulo costs ~40 cycles, several times a projection's arithmetic)."""
    while k < 0:
        k += n_az
    while k >= n_az:
        k -= n_az
    return k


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
        kk = _wrap(k0, n_az)
        for _ in range(k1 - k0 + 1):
            if best[kk] < ub:
                return True
            kk += 1
            if kk == n_az:
                kk = 0
        return False
    n_sec = sec_min.shape[0]
    kk = _wrap(k0, n_az)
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
def _ray_meets(k, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):  # pragma: no cover - compiled
    """Does the ray at bin k's centre meet the segment A→B (A − P = (ax, ay), B − P = (bx, by), B − A = (ex, ey))
    at d > 0? As in :func:`shadowmatch.core.tiles.edges.brute_force_bin_edges`: A and B on opposite sides of the ray,
    each side computed from the endpoint itself (``a × u``, ``b × u``; zero counts as the positive side), so that two
    edges sharing a vertex compute the same sign there and a ray through the vertex meets exactly one of them when
    they lie on opposite sides of it (watertight: a parameter ``s = (a × u) / (u × e)`` tested against 0 and 1 rounds
    differently for the two edges, and a ray through a tower's corner could miss both)."""
    kk = _wrap(k, n_az)
    ux = sin_c[kk]
    uy = cos_c[kk]
    uxe = ux * ey - uy * ex
    if abs(uxe) <= 1e-12:
        return False
    if (ax * uy - ay * ux >= 0.0) == (bx * uy - by * ux >= 0.0):
        return False
    # d = cross / uxe > 1e-9, without the division
    if uxe > 0.0:
        return cross > 1e-9 * uxe
    return cross < 1e-9 * uxe


BOX_EPS = 1e-6
"""Margin [m] around the boxes of the culling grid: a ray counts as missing a box only if it misses
the box grown by this much (the kernel's own ray–segment test rounds)."""


@njit(cache=True, inline="always")
def _box_bin_may_beat(kk, bx0, bx1, by0, by1, zcs, best, inv_s, inv_c):  # pragma: no cover - compiled
    """Can something in the box (relative to the point: [bx0, bx1] × [by0, by1]) up to ``zcs`` above the
    point beat the boundary at bin ``kk``? Only if the bin's centre ray enters the box, at a distance
    ``t_in`` with ``zcs / t_in`` above the boundary."""
    tx0 = bx0 * inv_s[kk]
    tx1 = bx1 * inv_s[kk]
    ty0 = by0 * inv_c[kk]
    ty1 = by1 * inv_c[kk]
    t_in = max(min(tx0, tx1), min(ty0, ty1))
    t_out = min(max(tx0, tx1), max(ty0, ty1))
    if t_out < t_in or t_out < 0.0:
        return False  # the ray misses the box
    return t_in <= 0.0 or best[kk] * t_in < zcs


@njit(cache=True, inline="always")
def _node_may_beat(x0, y0, z0, cx, cy, r, x_lo, y_lo, x_hi, y_hi, zmax, best, sec_min, dirty, inv_s, inv_c,
                   n_az, inv_step):  # pragma: no cover - compiled
    """False only if nothing in a cell or block of the culling grid can beat the boundary: its edges lie
    in the box [x_lo, x_hi] × [y_lo, y_hi] and the circle (cx, cy, r), up to height ``zmax``.

    Over the circle's angular span, a bin is examined only where the boundary is below the circle's
    bound ``(zmax − z0) / (D − r)`` (bin by bin, or by sectors for wide spans), and there only if its
    centre ray enters the box at a distance ``t_in`` with ``(zmax − z0) / t_in`` above the boundary."""
    zc = zmax - z0
    if zc <= 0.0:
        return False
    bx0 = x_lo - BOX_EPS - x0
    bx1 = x_hi + BOX_EPS - x0
    by0 = y_lo - BOX_EPS - y0
    by1 = y_hi + BOX_EPS - y0
    if bx0 <= 0.0 <= bx1 and by0 <= 0.0 <= by1:
        return True  # the point is in the box
    dx = cx - x0
    dy = cy - y0
    d2 = dx * dx + dy * dy
    if d2 <= 2.0 * r * r:
        return True  # too near for the circle's angular span: just process it
    dd = math.sqrt(d2)
    zcs = zc * BOUND_SLACK
    ub = zcs / (dd - r)
    # the circle's span (a superset of the box's): asin(r/d) <= r / sqrt(d² − r²), plus the fast atan2 margin
    half = r / math.sqrt(d2 - r * r) + FAST_EPS
    phic = _fast_atan2(dx, dy)
    k0 = math.ceil((phic - half) * inv_step - 0.5)
    k1 = math.floor((phic + half) * inv_step - 0.5)
    if k1 < k0:
        return False
    n = min(k1 - k0 + 1, n_az)
    kk = _wrap(k0, n_az)
    if n < 4 * SECTOR:
        for _ in range(n):
            if best[kk] < ub and _box_bin_may_beat(kk, bx0, bx1, by0, by1, zcs, best, inv_s, inv_c):
                return True
            kk += 1
            if kk == n_az:
                kk = 0
        return False
    # wide: sector by sector, bins only in the sectors whose minimum is below the circle's bound
    done = 0
    while done < n:
        q = kk // SECTOR
        q_end = min((q + 1) * SECTOR, n_az)
        m = min(q_end - kk, n - done)
        if _sec_min(best, sec_min, dirty, q, n_az) < ub:
            for j in range(kk, kk + m):
                if best[j] < ub and _box_bin_may_beat(j, bx0, bx1, by0, by1, zcs, best, inv_s, inv_c):
                    return True
        done += m
        kk += m
        if kk == n_az:
            kk = 0
    return False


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
def _bin_span(ax, ay, bx, by, fast, eps, inv_step):  # pragma: no cover - compiled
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
    return math.ceil((lo - eps) * inv_step - 0.5), math.floor((lo + span + eps) * inv_step - 0.5)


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
    px, py, pz, visit, E, N1, N2, always, eid,
    cell_start, cell_cx, cell_cy, cell_r, cell_zmax, cell_box,
    blk_start, blk_cx, blk_cy, blk_r, blk_zmax, blk_dc, blk_box,
    n_az, sin_c, cos_c, inv_s, inv_c, out_idx, out_el, out_dist, use_cull, warm, want_bins, want_values, stats,
    n_near, use_far, far_start, far_cell, far_ub, far_level,
):
    """The boundary of every point (``px``, ``py``, ``pz``): with ``want_bins`` the winning edge per
    bin into ``out_idx`` (the caller's edge numbers ``eid``, −1 for open sky), with ``want_values``
    elevation and distance into ``out_el``, ``out_dist``; always the runs of bins won by one edge.

    Returns ``(run_start, run_count, run_edge, run_len)``: point ``p``'s runs are
    ``run_edge[run_start[p] : run_start[p] + run_count[p]]`` (caller's numbers, −1 open sky) and their
    lengths in bins, starting at bin 0 (points are stored in ``visit`` order).

    Edges ``E`` (E, 6) with normals ``N1``, ``N2``, ``always`` and their caller's numbers ``eid``,
    sorted by cell, cells by block (``cell_start``, ``blk_start``: first edge of each cell, first cell
    of each block), with each cell's and block's bounding circle and top (``*_cx``, ``*_cy``, ``*_r``,
    ``*_zmax``) and each block's centre distance ``blk_dc``; ``sin_c``, ``cos_c`` of the bin-centre
    azimuths. Points are processed in the order ``visit`` (a permutation; neighbours one after the
    other make the warm start effective). ``stats`` counts the work
    (:data:`shadowmatch.worker.skymask.STAT_NAMES`).

    **The winner of a bin** is the edge with the highest tan(el) there, and among equal values the
    lowest ``eid``: a total order, so the result does not depend on the order in which edges are
    visited, and every shortcut (the culls, the warm start) that only skips edges which cannot beat
    the boundary leaves the winners bit-identical.

    **Warm start** (``warm``): each point first projects the edges that won a bin of the previous
    point in ``visit`` (a neighbour: mostly the same edges win), so the boundary is nearly final before
    the grid is visited and the culls skip more.
    """
    step = 2.0 * math.pi / n_az
    inv_step = n_az / (2.0 * math.pi)
    # Fast azimuths (error < 2.1e-4 rad) with exact trimming, unless bins are too fine for it.
    fast = step > 20.0 * FAST_EPS
    eps = FAST_EPS if fast else 0.0
    n_blk = blk_cx.shape[0]
    n_e = E.shape[0]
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
    seen = np.full(n_e, -1, np.int64)  # seen[e] == q: edge e was already projected for the q-th point
    cell_seen = np.full(cell_cx.shape[0], -1, np.int64)  # cell_seen[c] == q: far cell c looked at for point q
    won = np.full(n_e, -1, np.int64)
    wl = np.zeros(n_az, np.int64)  # the previous point's winners (distinct edges)
    nw = 0
    n_p = visit.shape[0]
    run_start = np.zeros(n_p, np.int64)
    run_count = np.zeros(n_p, np.int64)
    cap = max(64, 32 * n_p)
    run_edge = np.empty(cap, np.int64)
    run_len = np.empty(cap, np.int64)
    m = 0
    for q in range(visit.shape[0]):
        p = visit[q]
        x0 = px[p]
        y0 = py[p]
        z0 = pz[p]
        rho = math.sqrt(x0 * x0 + y0 * y0)
        _reset(best, idx, sec_min, dirty)
        min_best = 0.0
        changed = False
        for j in range(nw if warm else 0):
            e = wl[j]
            seen[e] = q
            stats[6] += 1
            # The same projection as below (kept inline: a helper taking the arrays costs 5-10x here).
            ax = E[e, 0] - x0
            ay = E[e, 1] - y0
            ha = E[e, 2] - z0
            bx = E[e, 3] - x0
            by = E[e, 4] - y0
            hb = E[e, 5] - z0
            if ha <= 0.0 and hb <= 0.0:
                continue
            if not always[e] and not _grazes(N1, N2, e, ax, ay, ha):
                continue
            ex = bx - ax
            ey = by - ay
            dz = hb - ha
            cross = ax * ey - ay * ex
            if abs(cross) <= 1e-12 * (ex * ex + ey * ey):
                continue
            k0, k1 = _bin_span(ax, ay, bx, by, fast, eps, inv_step)
            if fast:
                if k1 >= k0 and not _ray_meets(k0, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                    k0 += 1
                if k1 >= k0 and not _ray_meets(k1, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                    k1 -= 1
            if k1 < k0:
                continue
            inv = 1.0 / cross
            alpha = (ha * ey - dz * ay) * inv
            beta = (dz * ax - ha * ex) * inv
            kk = _wrap(k0, n_az)
            for _ in range(k1 - k0 + 1):
                t = alpha * sin_c[kk] + beta * cos_c[kk]
                if t > best[kk] or (t == best[kk] and idx[kk] >= 0 and eid[e] < eid[idx[kk]]):
                    best[kk] = t
                    idx[kk] = e
                    dirty[kk // SECTOR] = True
                    changed = True
                kk += 1
                if kk == n_az:
                    kk = 0
        # The cells to examine: first those of the near blocks (blocks by centre distance, cells within a
        # block likewise: phase 0), then the far cells bin by bin, each bin's in decreasing order of the bound
        # they have over the whole tile (phase 1: a bin is done as soon as its boundary reaches the next
        # bound, so far cells that nothing can show are never looked at). One copy of the edge loop below.
        phase = 0
        b = 0
        c = 0
        c_end = 0
        k = 0
        j = 0
        cc = 0
        while True:
            if phase == 0:
                if c < c_end:
                    cc = c
                    c += 1
                    if use_cull:
                        stats[1] += 1
                        if not _node_may_beat(x0, y0, z0, cell_cx[cc], cell_cy[cc], cell_r[cc], cell_box[cc, 0],
                                              cell_box[cc, 1], cell_box[cc, 2], cell_box[cc, 3], cell_zmax[cc], best,
                                              sec_min, dirty, inv_s, inv_c, n_az, inv_step):
                            continue
                else:
                    if b >= n_near:
                        if use_far and n_near < n_blk:
                            phase = 1
                            k = 0
                            j = far_start[0]
                        else:
                            break
                        continue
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
                        if not _node_may_beat(x0, y0, z0, blk_cx[b], blk_cy[b], blk_r[b], blk_box[b, 0], blk_box[b, 1],
                                              blk_box[b, 2], blk_box[b, 3], blk_zmax[b], best, sec_min, dirty, inv_s,
                                              inv_c, n_az, inv_step):
                            b += 1
                            continue
                    c = blk_start[b]
                    c_end = blk_start[b + 1]
                    b += 1
                    continue
            else:
                found = False
                while k < n_az:
                    if j >= far_start[k + 1] or far_level[j] <= best[k]:
                        k += 1  # this bin is done: no far cell left in it can beat its boundary
                        if k < n_az:
                            j = far_start[k]
                        continue
                    cc = far_cell[j]
                    j += 1
                    if cell_seen[cc] == q or far_ub[j - 1] <= best[k]:
                        continue
                    cell_seen[cc] = q
                    stats[8] += 1
                    if _node_may_beat(x0, y0, z0, cell_cx[cc], cell_cy[cc], cell_r[cc], cell_box[cc, 0],
                                      cell_box[cc, 1], cell_box[cc, 2], cell_box[cc, 3], cell_zmax[cc], best, sec_min,
                                      dirty, inv_s, inv_c, n_az, inv_step):
                        found = True
                        break
                if not found:
                    break
                stats[9] += 1
            stats[2] += cell_start[cc + 1] - cell_start[cc]
            for e in range(cell_start[cc], cell_start[cc + 1]):
                if seen[e] == q:
                    continue  # projected by the warm start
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
                k0, k1 = _bin_span(ax, ay, bx, by, fast, eps, inv_step)
                if fast:
                    # The approximate angles widened the range by eps: trim each end exactly
                    # (the ray at the bin centre must meet the segment: d > 0, A and B on opposite sides).
                    if k1 >= k0 and not _ray_meets(k0, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                        k0 += 1
                    if k1 >= k0 and not _ray_meets(k1, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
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
                # Every bin of the span takes the edge where its tan(el) = α sin θ + β cos θ is higher
                # (ties: the lower eid). (Inline: a helper taking the boundary arrays costs 5-10 % here.)
                kk = _wrap(k0, n_az)
                for _ in range(k1 - k0 + 1):
                    t = alpha * sin_c[kk] + beta * cos_c[kk]
                    if t > best[kk] or (t == best[kk] and idx[kk] >= 0 and eid[e] < eid[idx[kk]]):
                        best[kk] = t
                        idx[kk] = e
                        dirty[kk // SECTOR] = True
                        changed = True
                    kk += 1
                    if kk == n_az:
                        kk = 0
        # Output: the runs (and bins) in the caller's edge numbers; this point's winners for the next.
        if m + n_az > cap:
            cap = 2 * cap + n_az
            grown = np.empty(cap, np.int64)
            grown[:m] = run_edge[:m]
            run_edge = grown
            grown = np.empty(cap, np.int64)
            grown[:m] = run_len[:m]
            run_len = grown
        run_start[p] = m
        nw = 0
        prev = -2
        for k in range(n_az):
            e = idx[k]
            if e != prev:
                run_edge[m] = eid[e] if e >= 0 else -1
                run_len[m] = 1
                m += 1
                prev = e
                if e >= 0 and won[e] != q:
                    won[e] = q
                    wl[nw] = e
                    nw += 1
            else:
                run_len[m - 1] += 1
            if want_bins:
                out_idx[p, k] = eid[e] if e >= 0 else -1
        run_count[p] = m - run_start[p]
        if want_values:
            _winner_values(p, x0, y0, E, best, idx, sin_c, cos_c, out_el, out_dist)
    return run_start, run_count, run_edge[:m], run_len[:m]


@njit(cache=True, inline="always")
def _rotated(R, x, y, z):  # pragma: no cover - compiled
    """``R`` (the 3 × 3 rotation's rows, one after another, as a tuple) times (x, y, z), each row summed left to
    right."""
    return (R[0] * x + R[1] * y + R[2] * z, R[3] * x + R[4] * y + R[5] * z, R[6] * x + R[7] * y + R[8] * z)


@njit(cache=True, inline="always")
def _axis_signs(e, c_lo, c_hi, n1, n2):  # pragma: no cover - compiled
    """One axis's share of the tile cull's two signs over the box: (the larger |e − corner|, the least and greatest
    term of sign 1, of sign 2)."""
    d_lo = e - c_lo
    d_hi = e - c_hi
    u = n1 * d_lo
    v = n1 * d_hi
    w = n2 * d_lo
    x = n2 * d_hi
    return max(abs(d_lo), abs(d_hi)), min(u, v), max(u, v), min(w, x), max(w, x)


@njit(cache=True)
def transform_and_cull(E, N1, N2, always, rot, shift, corners, zmin, transform):  # pragma: no cover - compiled
    """The tile cull of :func:`shadowmatch.worker.skymask.candidate_edges` for every edge, after mapping the
    edges by the rigid motion ``x → rot·x + shift`` (normals by ``rot``) when ``transform``: one pass over the
    model's edges per tile (the numpy version built (E, 8, 3) arrays and transformed every edge first).

    ``corners`` (8, 3): the corners of the points' bounding box in the output frame; ``zmin`` the lowest
    point. Returns the indices of the edges kept and their coordinates and normals in the output frame."""
    n = E.shape[0]
    keep = np.empty(n, np.int64)
    outE = np.empty((n, 6))
    out1 = np.empty((n, 3))
    out2 = np.empty((n, 3))
    m = 0
    R = (rot[0, 0], rot[0, 1], rot[0, 2], rot[1, 0], rot[1, 1], rot[1, 2], rot[2, 0], rot[2, 1], rot[2, 2])
    s0, s1, s2 = shift[0], shift[1], shift[2]
    lx, ly, lz = corners[0, 0], corners[0, 1], corners[0, 2]
    hx, hy, hz = corners[7, 0], corners[7, 1], corners[7, 2]
    for i in range(n):
        if transform:
            ax, ay, az = _rotated(R, E[i, 0], E[i, 1], E[i, 2])
            ax, ay, az = ax + s0, ay + s1, az + s2
            bx, by, bz = _rotated(R, E[i, 3], E[i, 4], E[i, 5])
            bx, by, bz = bx + s0, by + s1, bz + s2
        else:
            ax, ay, az, bx, by, bz = E[i, 0], E[i, 1], E[i, 2], E[i, 3], E[i, 4], E[i, 5]
        if max(az, bz) <= zmin:
            continue  # entirely below every point
        if transform:
            p0, p1, p2 = _rotated(R, N1[i, 0], N1[i, 1], N1[i, 2])
            q0, q1, q2 = _rotated(R, N2[i, 0], N2[i, 1], N2[i, 2])
        else:
            p0, p1, p2, q0, q1, q2 = N1[i, 0], N1[i, 1], N1[i, 2], N2[i, 0], N2[i, 1], N2[i, 2]
        if not always[i]:
            # Over the box's 8 corners, per axis: the terms of a sign are smallest (largest) at one of the axis's two
            # ends, and rounded addition is monotonic, so the sum of the per-axis smallest (largest) terms, added in
            # the corners' order, is exactly the least (greatest) of the 8 corners' computed signs.
            sx, lo1, hi1, lo2, hi2 = _axis_signs(ax, lx, hx, p0, q0)
            sy, l1, h1, l2, h2 = _axis_signs(ay, ly, hy, p1, q1)
            sz, l1z, h1z, l2z, h2z = _axis_signs(az, lz, hz, p2, q2)
            lo1 = lo1 + l1 + l1z
            hi1 = hi1 + h1 + h1z
            lo2 = lo2 + l2 + l2z
            hi2 = hi2 + h2 + h2z
            scale = max(max(max(0.0, sx), sy), sz) + 1.0
            t1 = 1e-9 * scale * (abs(p0) + abs(p1) + abs(p2) + 1e-300)
            t2 = 1e-9 * scale * (abs(q0) + abs(q1) + abs(q2) + 1e-300)
            sg1 = int(lo1 > t1) - int(hi1 < -t1)
            sg2 = int(lo2 > t2) - int(hi2 < -t2)
            if sg1 * sg2 < 0:
                continue  # the silhouette test fails for every point of the box
        keep[m] = i
        outE[m, 0], outE[m, 1], outE[m, 2], outE[m, 3], outE[m, 4], outE[m, 5] = ax, ay, az, bx, by, bz
        out1[m, 0], out1[m, 1], out1[m, 2] = p0, p1, p2
        out2[m, 0], out2[m, 1], out2[m, 2] = q0, q1, q2
        m += 1
    return keep[:m], outE[:m], out1[:m], out2[:m]


@njit(cache=True)
def far_lists(cell_cx, cell_cy, cell_r, cell_zmax, first_far, tx, ty, rho, zmin, n_az):  # pragma: no cover - compiled
    """Per bin, the far cells (``first_far`` onwards) that some point of the tile may see in it, in decreasing
    order of a bound of their tan(elevation) valid for every point of the tile.

    The tile's points lie within ``rho`` of (``tx``, ``ty``), none below ``zmin``. A cell's circle (centre c,
    radius r) is seen from any of them within ``asin((r + rho) / D)`` of the azimuth of c from (tx, ty)
    (D = |c − (tx, ty)|: every direction from a point to the circle is that of c − (tx, ty) plus an offset of
    length at most r + rho), and below ``(zmax − zmin) / (D − r − rho)``; a cell nearer than r + rho gets
    every bin and no bound. Bounds carry ``BOUND_SLACK``; entries are sorted by bin, then by whole degrees
    of their bound, downwards (a counting sort). Returns ``(start (n_az + 1,), cell, ub, level)``: bin k's
    entries are ``start[k]:start[k + 1]``, ``ub`` each entry's bound, ``level`` a bound of every entry from
    there to the end of its bin."""
    n_c = cell_cx.shape[0]
    step = 2.0 * math.pi / n_az
    inv_step = 1.0 / step
    n_lvl = 91
    lvl_tan = np.empty(n_lvl)
    for v in range(n_lvl - 1):
        lvl_tan[v] = math.tan(math.radians(v + 1.0)) * BOUND_SLACK
    lvl_tan[n_lvl - 1] = math.inf
    k0s = np.empty(n_c, np.int64)
    k1s = np.empty(n_c, np.int64)
    ubs = np.empty(n_c)
    lvls = np.empty(n_c, np.int64)
    counts = np.zeros(n_az * n_lvl + 1, np.int64)
    for c in range(first_far, n_c):
        k0s[c] = 0
        k1s[c] = -1
        zc = cell_zmax[c] - zmin
        if zc <= 0.0:
            continue  # below every point
        dx = cell_cx[c] - tx
        dy = cell_cy[c] - ty
        dd = math.sqrt(dx * dx + dy * dy)
        rr = cell_r[c] + rho
        if dd <= rr * (1.0 + 1e-9) + 1e-6:
            k0 = 0
            k1 = n_az - 1
            ub = math.inf
        else:
            h = math.asin(min(1.0, rr / dd)) + 1e-9
            phi = math.atan2(dx, dy)
            k0 = math.ceil((phi - h) * inv_step - 0.5)
            k1 = math.floor((phi + h) * inv_step - 0.5)
            if k1 - k0 + 1 >= n_az:
                k0 = 0
                k1 = n_az - 1
            ub = zc / (dd - rr) * BOUND_SLACK
        lv = n_lvl - 1
        if ub < math.inf:
            lv = min(n_lvl - 2, max(0, int(math.degrees(math.atan(ub)))))
            while lv < n_lvl - 1 and lvl_tan[lv] < ub:
                lv += 1  # the level's bound must not be below the entry's
        k0s[c] = k0
        k1s[c] = k1
        ubs[c] = ub
        lvls[c] = lv
        for kk in range(k0, k1 + 1):
            counts[_wrap(kk, n_az) * n_lvl + (n_lvl - 1 - lv) + 1] += 1
    for i in range(1, counts.shape[0]):
        counts[i] += counts[i - 1]
    n_ent = counts[-1]
    cell = np.empty(n_ent, np.int64)
    ub_out = np.empty(n_ent)
    level = np.empty(n_ent)
    pos = counts[:-1].copy()
    for c in range(first_far, n_c):
        for kk in range(k0s[c], k1s[c] + 1):
            key = _wrap(kk, n_az) * n_lvl + (n_lvl - 1 - lvls[c])
            i = pos[key]
            pos[key] += 1
            cell[i] = c
            ub_out[i] = ubs[c]
            level[i] = lvl_tan[lvls[c]]
    start = np.empty(n_az + 1, np.int64)
    for kk in range(n_az):
        start[kk] = counts[kk * n_lvl]
    start[n_az] = n_ent
    return start, cell, ub_out, level


@njit(cache=True)
def cell_coords(E, cell_m):  # pragma: no cover - compiled
    """The culling grid's cell (column, row) of every edge's midpoint: ``floor(((a + b) / 2) / cell_m)``."""
    n = E.shape[0]
    ix = np.empty(n, np.int64)
    iy = np.empty(n, np.int64)
    for i in range(n):
        ix[i] = math.floor(0.5 * (E[i, 0] + E[i, 3]) / cell_m)
        iy[i] = math.floor(0.5 * (E[i, 1] + E[i, 4]) / cell_m)
    return ix, iy


@njit(cache=True)
def gather_edges(E, N1, N2, always, order):  # pragma: no cover - compiled
    """The kernel's edge rows in ``order`` (``E[order]``, ``N1[order]``, ``N2[order]``, ``always[order]``) in one
    pass: 0.2-0.3 of the time of four ``np.take``."""
    n = order.shape[0]
    e = np.empty((n, 6))
    n1 = np.empty((n, 3))
    n2 = np.empty((n, 3))
    a = np.empty(n, always.dtype)
    for j in range(n):
        i = order[j]
        for c in range(6):
            e[j, c] = E[i, c]
        for c in range(3):
            n1[j, c] = N1[i, c]
            n2[j, c] = N2[i, c]
        a[j] = always[i]
    return e, n1, n2, a


@njit(cache=True)
def runs_in_point_order(start, count, r_edge, r_len):  # pragma: no cover - compiled
    """The runs of every point ``p`` (``r_edge[start[p] : start[p] + count[p]]``, and their lengths, in the order
    the kernel wrote them) one point after the other."""
    n = 0
    for p in range(count.shape[0]):
        n += count[p]
    edges = np.empty(n, r_edge.dtype)
    lens = np.empty(n, r_len.dtype)
    m = 0
    for p in range(count.shape[0]):
        s = start[p]
        for i in range(count[p]):
            edges[m] = r_edge[s + i]
            lens[m] = r_len[s + i]
            m += 1
    return edges, lens


@njit(cache=True)
def cell_sort(cid):  # pragma: no cover - compiled
    """``np.argsort(cid, kind="stable")`` for the culling grid's cell numbers (``cid >= 0``): a counting sort where
    the numbers span at most a few times as many cells as there are edges, else a merge sort (both stable, so the
    same permutation)."""
    n = cid.shape[0]
    hi = 0
    for i in range(n):
        hi = max(hi, cid[i])
    if hi > 4 * n + 4096:
        return np.argsort(cid, kind="mergesort")
    start = np.zeros(hi + 2, np.int64)
    for i in range(n):
        start[cid[i] + 1] += 1
    for c in range(hi + 1):
        start[c + 1] += start[c]
    out = np.empty(n, np.int64)
    for i in range(n):
        c = cid[i]
        out[start[c]] = i
        start[c] += 1
    return out


@njit(cache=True)
def cell_bounds(E, order, cell_start, cell_cx, cell_cy):  # pragma: no cover - compiled
    """Per cell of the culling grid (its edges ``order[cell_start[c] : cell_start[c + 1]]``, its centre
    ``cell_cx``, ``cell_cy``): the radius of the circle about the centre that holds every end of its edges, their
    highest end, and their box ``(x_lo, y_lo, x_hi, y_hi)``: one pass over the edges in cell order. The radius is
    the root of the largest squared distance, one root per cell, grown by 1e-12 of itself so that it is never below
    the exact one (the culls it feeds carry margins far above that)."""
    n_c = cell_start.shape[0] - 1
    r = np.empty(n_c)
    z = np.empty(n_c)
    box = np.empty((n_c, 4))
    for c in range(n_c):
        cx = cell_cx[c]
        cy = cell_cy[c]
        rr = -math.inf
        zz = -math.inf
        x0 = math.inf
        y0 = math.inf
        x1 = -math.inf
        y1 = -math.inf
        for j in range(cell_start[c], cell_start[c + 1]):
            i = order[j]
            dax = E[i, 0] - cx
            day = E[i, 1] - cy
            dbx = E[i, 3] - cx
            dby = E[i, 4] - cy
            rr = max(rr, max(dax * dax + day * day, dbx * dbx + dby * dby))
            zz = max(zz, max(E[i, 2], E[i, 5]))
            x0 = min(x0, min(E[i, 0], E[i, 3]))
            y0 = min(y0, min(E[i, 1], E[i, 4]))
            x1 = max(x1, max(E[i, 0], E[i, 3]))
            y1 = max(y1, max(E[i, 1], E[i, 4]))
        r[c] = math.sqrt(rr) * (1.0 + 1e-12) if rr > 0.0 else 0.0
        z[c] = zz
        box[c, 0] = x0
        box[c, 1] = y0
        box[c, 2] = x1
        box[c, 3] = y1
    return r, z, box
