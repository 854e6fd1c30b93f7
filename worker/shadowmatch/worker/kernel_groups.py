"""The skymask kernel by groups of neighbouring points (numba): one visit of the culling grid per group.

:func:`shadowmatch.worker.kernel.project_points` visits the culling grid (blocks, cells, the far field's per-bin
lists) once per point, and on real LoD2 models most of its time goes to proving that nothing else beats the
boundary: cells checked, and edges tested that win no bin. :func:`project_groups` makes that proof once per group
of points a metre or two apart, exactly:

1. **Warm start.** Every point of the group projects the edges that won a bin at a point of the previous group (a
   neighbour). The least of the points' boundaries, ``L``, is then a lower bound of every point's exact boundary.
2. **One visit per group.** The grid is visited once, from the group's centre ``c``, with every cell's circle and
   box grown by the group's radius ``ρ`` (a ray from a point ``p`` of the group is the ray from ``c`` at the same
   azimuth moved by ``p − c``, so it can only meet what the ray from ``c`` meets in the grown box, and no nearer)
   and heights from the group's lowest point. An edge of an opened cell is taken up unless its bound
   ``(z_top − z_min) / (d − ρ)`` over the group (``d`` its distance from ``c``) is at most ``L`` in every bin its
   span can reach from the group (its azimuths from ``c`` widened by ``asin(ρ / d)``). The bound carries
   ``BOUND_SLACK``: an edge left out is strictly below every point's boundary wherever it could be seen, so it can
   neither win nor tie.
3. **Each edge taken up is projected onto every point of the group at once** (with each point's own per-edge cull,
   first the group's bound of the edge against the point's own boundary over the edge's bins from the group),
   and ``L`` rises in the bins that changed, so the visit's culls tighten as it goes, as they do for one point. An
   edge whose span from the group is narrower than :data:`NARROW_BINS` is tested bin by bin with the exact ray
   test at each point, without arctangents (the same bins).

The winners, and so the runs, are bit-identical to :func:`~shadowmatch.worker.kernel.project_points` (the same
projection, the same total order of ties: the highest tan(el), then the lowest ``eid``). The projection is the
same inline code as there (a helper taking the boundary arrays costs 5-10 % in this loop).
"""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.worker.kernel import (
    BOUND_SLACK,
    FAST_EPS,
    SECTOR,
    _bin_span,
    _cull_min,
    _edge_bound,
    _grazes,
    _node_may_beat,
    _ray_meets,
    _span_may_beat,
    _winner_values,
    _wrap,
    njit,
)

__all__ = ["NARROW_BINS", "project_groups"]

NARROW_BINS = 4
"""An edge whose bins from the group (its azimuths from the centre, widened) are fewer than this is tested bin by bin
at each point with the exact ray test, instead of through two arctangents and the trims."""


@njit(cache=True, inline="always")
def _group_edge_may_beat(E, e, cx, cy, zg, rg, low, sec_min, dirty, n_az, inv_step):  # pragma: no cover - compiled
    """``(may, k0, k1, ub)``: ``may`` False only if edge ``e`` is below ``low`` (a lower bound of every group point's
    boundary) wherever a point within ``rg`` of (``cx``, ``cy``), none below ``zg``, could see it; ``k0..k1``
    (unwrapped) the bins it can cover from any of those points (``k1 < k0``: not known, every bin); ``ub`` the bound
    of its tan(el) from any of those points (with ``BOUND_SLACK``; inf where none was formed)."""
    ztop = max(E[e, 2], E[e, 5]) - zg
    if ztop <= 0.0:
        return False, 0, -1, 0.0  # below every point of the group
    ax = E[e, 0] - cx
    ay = E[e, 1] - cy
    bx = E[e, 3] - cx
    by = E[e, 4] - cy
    ex = bx - ax
    ey = by - ay
    ee = ex * ex + ey * ey
    tt = 0.0
    if ee > 0.0:
        tt = min(1.0, max(0.0, -(ax * ex + ay * ey) / ee))
    qx = ax + tt * ex
    qy = ay + tt * ey
    dmin = math.sqrt(qx * qx + qy * qy)
    if not dmin > 1.5 * rg + 1e-6:
        return True, 0, -1, math.inf  # too near for a bound over the group
    ub = ztop / (dmin - rg) * BOUND_SLACK
    # the azimuths from the centre, widened by asin(rg / dmin) <= rg / sqrt(dmin² − rg²), and the fast atan2's margin
    widen = rg / math.sqrt(dmin * dmin - rg * rg) + FAST_EPS
    k0, k1 = _bin_span(ax, ay, bx, by, True, widen, inv_step)
    if k1 - k0 + 1 >= n_az:
        return _span_may_beat(0, n_az - 1, ub, low, sec_min, dirty, n_az), 0, -1, ub
    return _span_may_beat(k0, k1, ub, low, sec_min, dirty, n_az), k0, k1, ub


@njit(cache=True)
def project_groups(  # pragma: no cover - compiled
    px, py, pz, visit, group_start, w_init, E, N1, N2, always, eid,
    cell_start, cell_cx, cell_cy, cell_r, cell_zmax, cell_box,
    blk_start, blk_cx, blk_cy, blk_r, blk_zmax, blk_dc, blk_box,
    n_az, sin_c, cos_c, inv_s, inv_c, out_idx, out_el, out_dist, want_bins, want_values, stats,
    n_near, use_far, far_start, far_cell, far_ub, far_level,
):
    """The boundary of every point, as :func:`shadowmatch.worker.kernel.project_points` with the culls and the
    warm start (the same arguments, and the same results to the bit), by groups: group ``g`` is the points
    ``visit[group_start[g] : group_start[g + 1]]`` (neighbours, a metre or two apart), and groups follow one
    another as neighbours. ``w_init``: edges (indices into ``E``) for the first group's warm start (the winners
    of a neighbouring point; empty is correct but slow).

    Returns ``(run_start, run_count, run_edge, run_len, last_winners)``: the runs as ``project_points`` gives
    them, and the last group's winners (indices into ``E``: the next call's ``w_init``)."""
    step = 2.0 * math.pi / n_az
    inv_step = n_az / (2.0 * math.pi)
    fast = step > 20.0 * FAST_EPS
    eps = FAST_EPS if fast else 0.0
    n_blk = blk_cx.shape[0]
    n_e = E.shape[0]
    zmax_all = -1e300
    rmax = 0.0
    for b in range(n_blk):
        zmax_all = max(zmax_all, blk_zmax[b])
        rmax = max(rmax, blk_r[b])
    n_g = group_start.shape[0] - 1
    gmax = 1
    for g in range(n_g):
        gmax = max(gmax, group_start[g + 1] - group_start[g])
    n_sec = (n_az + SECTOR - 1) // SECTOR
    best_g = np.zeros((gmax, n_az))
    idx_g = np.full((gmax, n_az), -1, np.int64)
    sec_g = np.zeros((gmax, n_sec))
    dirty_g = np.zeros((gmax, n_sec), np.bool_)
    low = np.zeros(n_az)  # the group's lower bound: the least of its points' boundaries so far
    low_sec = np.zeros(n_sec)
    low_dirty = np.zeros(n_sec, np.bool_)
    seen = np.full(n_e, -1, np.int64)  # seen[e] == g: edge e was already taken up (or left out) for group g
    cell_seen = np.full(cell_cx.shape[0], -1, np.int64)  # cell_seen[c] == g: far cell c looked at for group g
    won = np.full(n_e, -1, np.int64)
    wl = np.empty(n_e, np.int64)  # the previous group's winners
    nw = 0
    for j in range(w_init.shape[0]):
        e = w_init[j]
        if won[e] != -2:
            won[e] = -2
            wl[nw] = e
            nw += 1
    n_p = visit.shape[0]
    run_start = np.zeros(n_p, np.int64)
    run_count = np.zeros(n_p, np.int64)
    cap = max(64, 32 * n_p)
    run_edge = np.empty(cap, np.int64)
    run_len = np.empty(cap, np.int64)
    m = 0
    touch = np.full(n_az, -1, np.int64)  # touch[k] == stamp: bin k's boundary rose at some point for this edge
    tl = np.empty(n_az, np.int64)
    stamp = 0
    for g in range(n_g):
        a0 = group_start[g]
        ng = group_start[g + 1] - a0
        if ng == 0:
            continue
        # the group's centre, radius and lowest point
        cx = 0.0
        cy = 0.0
        zg = 1e300
        for i in range(ng):
            p = visit[a0 + i]
            cx += px[p]
            cy += py[p]
            zg = min(zg, pz[p])
        cx /= ng
        cy /= ng
        rg = 0.0
        for i in range(ng):
            p = visit[a0 + i]
            rg = max(rg, math.sqrt((px[p] - cx) ** 2 + (py[p] - cy) ** 2))
        rg = rg * (1.0 + 1e-9) + 1e-9
        rho = math.sqrt(cx * cx + cy * cy) + rg
        for i in range(ng):
            for k in range(n_az):
                best_g[i, k] = 0.0
                idx_g[i, k] = -1
            for s in range(n_sec):
                sec_g[i, s] = 0.0
                dirty_g[i, s] = False
        for k in range(n_az):
            low[k] = 0.0
        for s in range(n_sec):
            low_sec[s] = 0.0
            low_dirty[s] = False
        min_low = 0.0
        changed = False
        # The edges to project onto every point of the group, one by one: first the warm ones (phase -1), then
        # those of the group's visit (blocks and cells near the group: phase 0; the far cells bin by bin: phase 1)
        # that its bound lets beat the least of the points' boundaries (which rises as they are projected).
        phase = -1
        jw = 0
        b = 0
        c = 0
        c_end = 0
        k = 0
        j = 0
        cc = 0
        ce = 0
        ce_end = 0
        while True:
            warm = phase == -1
            gk0 = 0
            gk1 = -1
            gub = math.inf
            if warm:
                if jw >= nw:
                    phase = 0
                    continue
                e = wl[jw]
                jw += 1
                seen[e] = g
                stats[6] += ng
            elif ce < ce_end:
                e = ce
                ce += 1
                if seen[e] == g:
                    continue
                seen[e] = g
                may, gk0, gk1, gub = _group_edge_may_beat(E, e, cx, cy, zg, rg, low, low_sec, low_dirty, n_az,
                                                          inv_step)
                if not may:
                    continue
            else:
                if phase == 0:
                    if c < c_end:
                        cc = c
                        c += 1
                        stats[1] += 1
                        if not _node_may_beat(cx, cy, zg, cell_cx[cc], cell_cy[cc], cell_r[cc] + rg,
                                              cell_box[cc, 0] - rg, cell_box[cc, 1] - rg, cell_box[cc, 2] + rg,
                                              cell_box[cc, 3] + rg, cell_zmax[cc], low, low_sec, low_dirty, inv_s,
                                              inv_c, n_az, inv_step):
                            continue
                    else:
                        if b >= n_near:
                            if use_far and n_near < n_blk:
                                phase = 1
                                k = 0
                                j = far_start[0]
                                continue
                            break
                        dlow = blk_dc[b] - rho - rmax
                        if dlow > 0.0:
                            if changed:
                                min_low = _cull_min(low)
                                changed = False
                            if (zmax_all - zg) * BOUND_SLACK <= min_low * dlow:
                                break  # no remaining block (by centre distance) can beat the group's lowest bin
                        stats[0] += 1
                        if not _node_may_beat(cx, cy, zg, blk_cx[b], blk_cy[b], blk_r[b] + rg, blk_box[b, 0] - rg,
                                              blk_box[b, 1] - rg, blk_box[b, 2] + rg, blk_box[b, 3] + rg, blk_zmax[b],
                                              low, low_sec, low_dirty, inv_s, inv_c, n_az, inv_step):
                            b += 1
                            continue
                        c = blk_start[b]
                        c_end = blk_start[b + 1]
                        b += 1
                        continue
                else:
                    found = False
                    while k < n_az:
                        if j >= far_start[k + 1] or far_level[j] <= low[k]:
                            k += 1
                            if k < n_az:
                                j = far_start[k]
                            continue
                        cc = far_cell[j]
                        j += 1
                        if cell_seen[cc] == g or far_ub[j - 1] <= low[k]:
                            continue
                        cell_seen[cc] = g
                        stats[8] += 1
                        if _node_may_beat(cx, cy, zg, cell_cx[cc], cell_cy[cc], cell_r[cc] + rg, cell_box[cc, 0] - rg,
                                          cell_box[cc, 1] - rg, cell_box[cc, 2] + rg, cell_box[cc, 3] + rg,
                                          cell_zmax[cc], low, low_sec, low_dirty, inv_s, inv_c, n_az, inv_step):
                            found = True
                            break
                    if not found:
                        break
                    stats[9] += 1
                ce = cell_start[cc]
                ce_end = cell_start[cc + 1]
                continue
            # Edge e onto every point of the group (the projection of project_points), then the group's lower
            # bound in the bins that rose.
            stamp += 1
            nt = 0
            stats[2] += ng
            span_known = gk1 >= gk0
            for i in range(ng):
                if span_known:
                    # The group's bound against this point's own boundary (at or above the group's least, which the
                    # edge passed): below it in every bin the edge can reach from the group, the edge can neither win
                    # nor tie at this point. Bin by bin (a call to _span_may_beat here was slower).
                    kk = gk0 % n_az
                    below = True
                    for _ in range(gk1 - gk0 + 1):
                        if best_g[i, kk] < gub:
                            below = False
                            break
                        kk += 1
                        if kk == n_az:
                            kk = 0
                    if below:
                        continue
                p = visit[a0 + i]
                x0 = px[p]
                y0 = py[p]
                z0 = pz[p]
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
                stats[3] += 1
                best = best_g[i]
                idx = idx_g[i]
                dirty = dirty_g[i]
                each = fast and gk1 >= gk0 and gk1 - gk0 < NARROW_BINS
                if each:
                    # A narrow span from the group: each of its bins by the exact ray test (no arctangent). The same
                    # bins as through the arctangents: those inside the edge's azimuths by more than the fast atan2's
                    # margin meet it in both ways, and the others are decided by this same test in both.
                    k0 = gk0
                    k1 = gk1
                else:
                    k0, k1 = _bin_span(ax, ay, bx, by, fast, eps, inv_step)
                    if fast:
                        if k1 >= k0 and not _ray_meets(k0, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                            k0 += 1
                        if k1 >= k0 and not _ray_meets(k1, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                            k1 -= 1
                    if k1 < k0:
                        continue
                    if not warm and k1 - k0 >= SECTOR:
                        ub = _edge_bound(ax, ay, ex, ey, ha, hb)
                        if ub < math.inf and not _span_may_beat(k0, k1, ub, best, sec_g[i], dirty, n_az):
                            continue
                # the line (once a bin meets the edge), then every bin takes the edge where its tan(el) is higher
                have = False
                alpha = 0.0
                beta = 0.0
                kk = _wrap(k0, n_az)
                for _ in range(k1 - k0 + 1):
                    if not each or _ray_meets(kk, n_az, sin_c, cos_c, ax, ay, bx, by, ex, ey, cross):
                        if not have:
                            have = True
                            inv = 1.0 / cross
                            alpha = (ha * ey - dz * ay) * inv
                            beta = (dz * ax - ha * ex) * inv
                            stats[4] += 1
                        stats[5] += 1
                        t = alpha * sin_c[kk] + beta * cos_c[kk]
                        if t > best[kk] or (t == best[kk] and idx[kk] >= 0 and eid[e] < eid[idx[kk]]):
                            best[kk] = t
                            idx[kk] = e
                            dirty[kk // SECTOR] = True
                            if touch[kk] != stamp:
                                touch[kk] = stamp
                                tl[nt] = kk
                                nt += 1
                    kk += 1
                    if kk == n_az:
                        kk = 0
            for t_i in range(nt):
                kk = tl[t_i]
                v = best_g[0, kk]
                for i in range(1, ng):
                    v = min(v, best_g[i, kk])
                if v != low[kk]:
                    low[kk] = v
                    low_dirty[kk // SECTOR] = True
                    changed = True
        # Output: each point's runs (and bins, values); the group's winners for the next group.
        if m + ng * n_az > cap:
            cap = 2 * cap + ng * n_az
            grown = np.empty(cap, np.int64)
            grown[:m] = run_edge[:m]
            run_edge = grown
            grown = np.empty(cap, np.int64)
            grown[:m] = run_len[:m]
            run_len = grown
        nw = 0
        for i in range(ng):
            p = visit[a0 + i]
            idx = idx_g[i]
            run_start[p] = m
            prev = -2
            for k in range(n_az):
                e = idx[k]
                if e != prev:
                    run_edge[m] = eid[e] if e >= 0 else -1
                    run_len[m] = 1
                    m += 1
                    prev = e
                    if e >= 0 and won[e] != g:
                        won[e] = g
                        wl[nw] = e
                        nw += 1
                else:
                    run_len[m - 1] += 1
                if want_bins:
                    out_idx[p, k] = eid[e] if e >= 0 else -1
            run_count[p] = m - run_start[p]
            if want_values:
                _winner_values(p, px[p], py[p], E, best_g[i], idx, sin_c, cos_c, out_el, out_dist)
    return run_start, run_count, run_edge[:m], run_len[:m], wl[:nw].copy()
