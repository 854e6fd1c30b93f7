"""The compiled part of :mod:`shadowmatch.worker.runmerge` (numba), in its own module so that the functions are
module-level (numba caches those on disk; closures are compiled again in every process) while ``runmerge`` itself
stays importable without numba (the CLI's parsers import its defaults)."""

from __future__ import annotations

import math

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


@njit(cache=True, inline="always")
def far_end_bin(edges, e, px, py, n_az):  # pragma: no cover - compiled
    """The first bin boundary past the far (clockwise) end of edge ``e`` seen from (px, py), unwrapped: a run of
    ``e`` that ends there ends where format 2 predicts it from ``e`` alone (docs/tile-format.md §7; here in float64,
    a heuristic, not the decoder's arithmetic)."""
    p0 = math.atan2(edges[e, 0] - px, edges[e, 1] - py)
    p1 = math.atan2(edges[e, 3] - px, edges[e, 4] - py)
    d = p1 - p0
    if d >= math.pi:
        d -= 2.0 * math.pi
    elif d < -math.pi:
        d += 2.0 * math.pi
    far = p1 if d >= 0.0 else p0
    return math.floor(far * n_az / (2.0 * math.pi) - 0.5) + 1


@njit(cache=True, inline="always")
def far_end_gap(far_bin, k, n_az):  # pragma: no cover - compiled
    """Bins from bin boundary ``k`` to ``far_bin`` (:func:`far_end_bin`), modulo ``n_az`` into [−n_az/2, n_az/2): 0
    where a run of the edge that ends at ``k`` ends where format 2 predicts it from the edge alone."""
    g = (far_bin - k) % n_az
    return g - n_az if 2 * g >= n_az else g


@njit(cache=True, inline="always")
def _far_bin_cached(edges, e, px, py, n_az, p, stamp, cache):  # pragma: no cover - compiled
    """:func:`far_end_bin` of edge ``e`` at point ``p``, computed once per point (``stamp[e] == p``: in ``cache``)."""
    if stamp[e] != p:
        stamp[e] = p
        cache[e] = far_end_bin(edges, e, px, py, n_az)
    return cache[e]


@njit(cache=True)
def merge(px, py, pz, pzq, edges, edges_q, run_counts, run_lengths, run_edges, sin_c, cos_c,
          tan_tol, dist_rel, window, snap, min_saving, far_end_ties, out_lengths, out_edges,
          out_counts):  # pragma: no cover - compiled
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
    # far_bin[e]: edge e's far_end_bin at point p where far_stamp[e] == p (format 2's ties; computed when first asked)
    far_stamp = np.full(edges.shape[0] if far_end_ties else 0, -1, dtype=np.int64)
    far_bin = np.empty(edges.shape[0] if far_end_ties else 0, dtype=np.int64)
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
                if j > best_reach or (far_end_ties and j == best_reach and abs(
                        far_end_gap(_far_bin_cached(edges_q, c, x, y, n_az, p, far_stamp, far_bin), j, n_az)) < abs(
                        far_end_gap(_far_bin_cached(edges_q, best_e, x, y, n_az, p, far_stamp, far_bin), j, n_az))):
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


@njit(cache=True)
def find_repairs(px, py, pz, pzq, edges, edges_q, x_counts, x_lengths, x_edges, counts, lengths, ids, same, sin_c,
                 cos_c, tan_tol, dist_rel, dist_abs_m, half_width_m, quantum_m, out_point, out_bin, out_geom,
                 stats):  # pragma: no cover - compiled
    """Bins on their exact edge whose decoded value misses the exact one; a repair segment for each.

    ``x_*`` the exact runs (the reference), ``counts, lengths, ids`` the runs to be written (merged or exact, each
    point's bins in the same order; ``same``: they are the exact runs). A bin whose written edge is its exact winner is decoded as the decoder will
    (``edges_q``, ``pzq``) and compared with the exact value (``edges``, ``pz``); one that misses (elevation beyond
    ``tan_tol``, a finite distance beyond ``max(dist_rel·d, dist_abs_m)``, or finite in one and +inf in the other)
    gets a segment across its ray at the exact crossing and height, ``2·half_width_m`` long (or, if that misses,
    as far beyond the crossing as the distance tolerance allows, at the exact elevation), which is checked at
    quantised coordinates in the same way. Rows ``0..n-1`` of ``out_point, out_bin, out_geom`` (capacity: their
    length) are the repairs that pass; returns ``n``. ``stats``: [bins checked, bins that missed, repaired, missed
    and not repairable (no finite exact crossing, or the repair misses too), missed beyond the capacity]."""
    n_az = sin_c.shape[0]
    cap = out_point.shape[0]
    x_edge = np.empty(n_az, dtype=np.int64)
    tan_tol2 = tan_tol * tan_tol
    fr = (1.0 + dist_rel) / dist_rel if dist_rel > 0.0 else 0.0  # the distances' whole-run bound: (1 + rel) / rel
    fr2 = fr * fr
    n = 0
    r0x = 0
    r0 = 0
    for p in range(counts.shape[0]):
        if not same:  # (else every bin is on its exact edge)
            k = 0
            for i in range(x_counts[p]):
                for j in range(k, k + x_lengths[r0x + i]):
                    x_edge[j] = x_edges[r0x + i]
                k += x_lengths[r0x + i]
            r0x += x_counts[p]
        x = px[p]
        y = py[p]
        z = pz[p]
        zq = pzq[p]
        k = 0
        for i in range(counts[p]):
            e = ids[r0 + i]
            ln = lengths[r0 + i]
            if e >= 0:
                a, b, g, d = coef(edges_q, e, x, y, zq)
                ax, bx, gx, dx = coef(edges, e, x, y, z)
                # The whole run at once where it can be: |Δ tan el| ≤ hypot(Δα, Δβ) at every θ, and likewise
                # |Δ(1/d)| ≤ Δi; so the elevations pass if hypot(Δα, Δβ) ≤ tan_tol, and the distances if 1/d
                # exceeds Δi·(1 + rel)/rel over the run: 1/d is a sinusoid in θ, whose minimum over an arc under
                # 180° with both ends inside its positive half is at an end. Compared as squares: math.hypot
                # (which guards against overflow that these values never reach) made this check 1.6x slower.
                da = a - ax
                db = b - bx
                whole = da * da + db * db <= tan_tol2 and ln * 2 < n_az and dist_rel > 0.0
                if whole:
                    dg = g - gx
                    dd_ = d - dx
                    mn = min(gx * sin_c[k] + dx * cos_c[k], gx * sin_c[k + ln - 1] + dx * cos_c[k + ln - 1])
                    whole = mn > 0.0 and mn * mn > (dg * dg + dd_ * dd_) * fr2
                if whole:
                    if same:
                        stats[0] += ln
                    else:
                        for j in range(k, k + ln):
                            if x_edge[j] == e:
                                stats[0] += 1
                    k += ln
                    continue
                for j in range(k, k + ln):
                    if not same and x_edge[j] != e:
                        continue  # a merged bin: checked by the merging against its own exact winner
                    stats[0] += 1
                    s = sin_c[j]
                    c = cos_c[j]
                    te = max(ax * s + bx * c, 0.0)
                    ie = gx * s + dx * c
                    if _within(max(a * s + b * c, 0.0), g * s + d * c, te, ie, tan_tol, dist_rel, dist_abs_m):
                        continue
                    stats[1] += 1
                    if ie <= 0.0:
                        stats[3] += 1  # no finite exact crossing to put a segment at
                        continue
                    if n >= cap:
                        stats[4] += 1
                        continue
                    ok = False
                    for attempt in range(2):
                        # at the exact distance; failing that (a point within millimetres of its edge, where the
                        # quantum moves the crossing by its own size), as far beyond it as the distance tolerance
                        # lets: at a steep elevation the height then carries it
                        dd = 1.0 / ie
                        if attempt == 1:
                            dd += 0.9 * max(dist_rel * dd, dist_abs_m)
                        cx = x + dd * s
                        cy = y + dd * c
                        cz = z + dd * te
                        g0 = out_geom[n]
                        g0[0] = np.rint((cx - half_width_m * c) / quantum_m) * quantum_m
                        g0[1] = np.rint((cy + half_width_m * s) / quantum_m) * quantum_m
                        g0[2] = np.rint(cz / quantum_m) * quantum_m
                        g0[3] = np.rint((cx + half_width_m * c) / quantum_m) * quantum_m
                        g0[4] = np.rint((cy - half_width_m * s) / quantum_m) * quantum_m
                        g0[5] = g0[2]
                        ra, rb, rg, rd = coef(out_geom, n, x, y, zq)
                        if _within(max(ra * s + rb * c, 0.0), rg * s + rd * c, te, ie, tan_tol, dist_rel, dist_abs_m):
                            ok = True
                            break
                    if not ok:
                        stats[3] += 1
                        continue
                    out_point[n] = p
                    out_bin[n] = j
                    n += 1
                    stats[2] += 1
            k += ln
        r0 += counts[p]
    return n


@njit(cache=True, inline="always")
def _within(t, inv, te, ie, tan_tol, dist_rel, dist_abs_m):  # pragma: no cover - compiled
    """The decoded (tan el, 1/d) against the exact one: the elevation within the tolerance (no division), the
    distance within ``max(dist_rel·d, dist_abs_m)`` where both are finite, +inf exactly where the exact is."""
    if abs(t - te) > tan_tol * (1.0 + t * te):
        return False
    if (inv > 0.0) != (ie > 0.0):
        return False
    # |1/inv − 1/ie| ≤ max(rel/ie, abs) ⇔ |ie − inv| ≤ max(rel·inv, abs·inv·ie) for inv, ie > 0: no division
    return ie <= 0.0 or abs(ie - inv) <= max(dist_rel * inv, dist_abs_m * inv * ie)


@njit(cache=True)
def split_runs(counts, lengths, ids, rep_point, rep_bin, first_id, out_counts, out_lengths,
               out_ids):  # pragma: no cover - compiled
    """The runs with each repaired bin (``rep_point, rep_bin``, sorted by point then bin) as a run of its own on
    edge ``first_id + r`` (r: the repair's row); returns the number of runs written."""
    o = 0
    r0 = 0
    q = 0
    nq = rep_point.shape[0]
    for p in range(counts.shape[0]):
        cnt = 0
        k = 0
        for i in range(counts[p]):
            e = ids[r0 + i]
            end = k + lengths[r0 + i]
            start = k
            while q < nq and rep_point[q] == p and rep_bin[q] < end:
                j = rep_bin[q]
                if j > start:
                    out_ids[o] = e
                    out_lengths[o] = j - start
                    o += 1
                    cnt += 1
                out_ids[o] = first_id + q
                out_lengths[o] = 1
                o += 1
                cnt += 1
                start = j + 1
                q += 1
            if end > start:
                out_ids[o] = e
                out_lengths[o] = end - start
                o += 1
                cnt += 1
            k = end
        out_counts[p] = cnt
        r0 += counts[p]
    return o


@njit(cache=True)
def snap_ends(px, py, pz, pzq, edges, edges_q, x_counts, x_lengths, x_edges, counts, lengths, ids, res, sin_c, cos_c,
              tan_tol, dist_rel, out_lengths):  # pragma: no cover - compiled
    """Each run end moved to its format 2 prediction where the bins that then change edge stay within the
    tolerance: :func:`shadowmatch.worker.runmerge.snap_runs`. ``res`` the runs' residuals (true − predicted end,
    every run but each point's last, in run order). Returns the number of ends moved."""
    n_az = sin_c.shape[0]
    f_lo = 1.0 / (1.0 + dist_rel)
    f_hi = 1.0 / (1.0 - dist_rel)
    t_ex = np.empty(n_az)
    i_ex = np.empty(n_az)
    x_e = np.empty(n_az, dtype=np.int64)
    moved = 0
    r0x = 0
    r0 = 0
    q = 0
    for p in range(counts.shape[0]):
        x = px[p]
        y = py[p]
        z = pz[p]
        zq = pzq[p]
        k = 0
        for i in range(x_counts[p]):  # the exact values at every bin centre
            e = x_edges[r0x + i]
            a = 0.0
            b = 0.0
            g = 0.0
            d = 0.0
            if e >= 0:
                a, b, g, d = coef(edges, e, x, y, z)
            for j in range(k, k + x_lengths[r0x + i]):
                x_e[j] = e
                t_ex[j] = max(a * sin_c[j] + b * cos_c[j], 0.0)
                i_ex[j] = g * sin_c[j] + d * cos_c[j]
            k += x_lengths[r0x + i]
        r0x += x_counts[p]
        nr = counts[p]
        for i in range(nr):
            out_lengths[r0 + i] = lengths[r0 + i]
        start = 0
        for i in range(nr - 1):
            end = start + out_lengths[r0 + i]
            nxt_end = end + out_lengths[r0 + i + 1]
            r = res[q]
            q += 1
            ea = ids[r0 + i]
            eb = ids[r0 + i + 1]
            new_end = end - r
            if r != 0 and ea >= 0 and eb >= 0 and start < new_end < nxt_end:  # both runs keep a bin
                c = eb if r > 0 else ea  # the edge that takes the bins between the two ends
                lo = min(new_end, end)
                hi = max(new_end, end)
                a, b, g, d = coef(edges_q, c, x, y, zq)
                ok = True
                for j in range(lo, hi):
                    ie = i_ex[j]
                    if x_e[j] < 0 or ie <= 0.0:  # open sky stays open sky; a +inf distance only on its own edge
                        ok = False
                        break
                    t = max(a * sin_c[j] + b * cos_c[j], 0.0)
                    te = t_ex[j]
                    inv = g * sin_c[j] + d * cos_c[j]
                    if abs(t - te) > tan_tol * (1.0 + t * te) or inv < ie * f_lo or inv > ie * f_hi:
                        ok = False
                        break
                if ok:
                    out_lengths[r0 + i] = new_end - start
                    out_lengths[r0 + i + 1] = nxt_end - new_end
                    end = new_end
                    moved += 1
            start = end
        r0 += nr
    return moved
