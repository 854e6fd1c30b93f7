"""The compiled envelope coder of :mod:`shadowmatch.core.tiles.envelope` (imported only by it, and only when numba
is installed). The same operations in the same order as the numpy coder there, so that both give the same streams
and the same runs (no fastmath: no fused multiply-add, no reassociation).

Per point: the candidates (the winners of the point above, then the point's new edges), their lines and both
ends' arctangents in loops on vector lanes, then each candidate's bins into a table of two turns (no wrap-around
inside the loop), folded into one turn at the end. The winners of a point are kept per grid column (the point
below needs only those), so the memory is one row's worth, whatever the tile."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shadowmatch.core.tiles._runpredict_kernels import PAD, atan2_poly, wrap


@njit(cache=True, fastmath=False)
def _scratch(n_az, cmax):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """The per-point work arrays: candidates (up to ``cmax``, padded to whole vector lanes) and the bins' table of
    two turns."""
    cm = (cmax + PAD - 1) // PAD * PAD + PAD
    return (np.zeros(cm, np.int64), np.zeros((6, cm)), np.zeros(cm), np.zeros(cm), np.zeros(2 * cm, np.float32),
            np.zeros(2 * cm, np.float32), np.zeros(2 * cm, np.float32), np.zeros(cm, np.int64),
            np.zeros(cm, np.int64), np.zeros(2 * n_az), np.full(2 * n_az, -1, np.int64), np.zeros(cm, np.bool_),
            np.full(n_az, -1, np.int64), np.full(n_az + 1, -1, np.int64))


@njit(cache=True, fastmath=False)
def _rows(n_side, n_az, n_e):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    """Per grid column the winners of its last decoded point (a point's winners are at most n_az: each keeps a
    bin), their count and that point's row; and a mark per edge."""
    return (np.zeros((n_side, n_az), np.int64), np.zeros(n_side, np.int64), np.full(n_side, -2, np.int64),
            np.full(n_e, -1, np.int64))


@njit(cache=True, fastmath=False, inline="always")
def _spans(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Each candidate ``cand[:nc]`` seen from (x, y, z) over its bins, into the table of two turns ``best``, ``idx``
    (the highest tan el and its candidate; ties keep the earlier one); returns the bins the candidates cover."""
    ncp = (nc + PAD - 1) // PAD * PAD
    for j in range(nc):
        e = cand[j]
        for r in range(6):
            g[r, j] = eq[e, r]
    for j in range(nc, ncp):
        for r in range(6):
            g[r, j] = 0.0
    for j in range(ncp):  # the lines (format 2's α, β), on vector lanes
        ax = g[0, j] - x
        ay = g[1, j] - y
        ha = g[2, j] - z
        hb = g[5, j] - z
        ex = g[3, j] - g[0, j]
        ey = g[4, j] - g[1, j]
        dz = g[5, j] - g[2, j]
        c = ax * ey - ay * ex
        ok = abs(c) >= 1e-12 and (ha > 0.0 or hb > 0.0)
        r = 1.0 / (c if ok else 1.0)  # type: ignore[assignment]
        al[j] = (ha * ey - dz * ay) * r if ok else 0.0
        be[j] = (dz * ax - ha * ex) * r if ok else 0.0
        yy[j] = np.float32(ax)
        xx[j] = np.float32(ay)
        yy[ncp + j] = np.float32(g[3, j] - x)
        xx[ncp + j] = np.float32(g[4, j] - y)
    for j in range(2 * ncp):
        ph[j] = atan2_poly(yy[j], xx[j])
    for j in range(ncp):  # the bins whose centres lie between the two ends' azimuths
        p0 = np.float64(ph[j])
        p1 = np.float64(ph[ncp + j])
        w = wrap(p1 - p0, -math.pi)
        nu = p0 if w >= 0.0 else p1
        k0 = math.ceil(nu * inv - 0.5)
        k1 = math.floor((nu + abs(w)) * inv - 0.5)
        sh = n_az if k0 < 0 else 0
        k0a[j] = k0 + sh
        k1a[j] = k1 + sh
    tot = 0
    for j in range(nc):
        a = al[j]
        b = be[j]
        if a == 0.0 and b == 0.0:
            continue
        cnt = k1a[j] - k0a[j] + 1
        if cnt <= 0:
            continue
        tot += cnt
        k0u = np.uint64(k0a[j])  # unsigned: no wrap-around of negative indices in the loop
        for kk in range(cnt):
            kb = k0u + np.uint64(kk)
            t = a * s2[kb] + b * c2[kb]
            u = t > best[kb]
            best[kb] = t if u else best[kb]
            idx[kb] = j if u else idx[kb]
    return tot


@njit(cache=True, fastmath=False, inline="always")
def _fold(n_az, best, idx, j1, j2):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Bin k's winner from the two turns of the table (ties to the earlier candidate; −1: none)."""
    b1 = best[j1]
    b2 = best[j2]
    i1 = idx[j1]
    i2 = idx[j2]
    u = (b2 > b1) | ((b2 == b1) & (i2 >= 0) & ((i1 < 0) | (i2 < i1)))
    return i2 if u else i1


@njit(cache=True, fastmath=False, inline="always")
def _envelope(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx, fi, fe):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The envelope of candidates ``cand[:nc]`` seen from (x, y, z): per bin the winning candidate's index into
    ``fi`` (−1: none above the horizon) and its edge into ``fe``; returns the bins the candidates cover."""
    tot = _spans(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx)
    for k in range(n_az):  # the two turns folded, ties to the earlier candidate; the table reset
        j = _fold(n_az, best, idx, k, k + n_az)
        fi[k] = j
        fe[k] = cand[j] if j >= 0 else -1
        best[k] = 0.0
        best[k + n_az] = 0.0
        idx[k] = -1
        idx[k + n_az] = -1
    return tot


@njit(cache=True, fastmath=False, inline="always")
def _apply_exceptions(x0, x1, exc_bin, exc_len, exc_edge, fi, fe):  # type: ignore[no-untyped-def]  # pragma: no cover
    for w in range(x0, x1):
        e = exc_edge[w]
        for k in range(exc_bin[w], exc_bin[w] + exc_len[w]):
            fe[k] = e
            fi[k] = -1


@njit(cache=True, fastmath=False, inline="always")
def _keep_winners(i, col, cand, nc, n_az, fi, won, x0, x1, exc_edge, mark, colwin, colcnt):  # type: ignore[no-untyped-def]  # pragma: no cover
    """The point's winners into its column's list: the candidates that keep a bin, in candidate order, then the
    exceptions' edges not among them, in exception order."""
    for j in range(nc):
        won[j] = False
    for k in range(n_az):
        if fi[k] >= 0:
            won[fi[k]] = True
    m = 0
    for j in range(nc):
        if won[j]:
            mark[cand[j]] = i
            colwin[col, m] = cand[j]
            m += 1
    for w in range(x0, x1):
        e = exc_edge[w]
        if e >= 0 and mark[e] != i:
            mark[e] = i
            colwin[col, m] = e
            m += 1
    colcnt[col] = m


@njit(cache=True, fastmath=False, error_model="numpy")
def decode(eq, px, py, pz, gidx, n_side, s2, c2, new_start, new_ids, exc_start, exc_bin, exc_len, exc_edge,  # type: ignore[no-untyped-def]
           out_counts, out_lengths, out_edges):  # pragma: no cover - compiled
    """A tile's runs (into ``out_*``, capacity ``len(out_lengths)``) from its streams; returns the number of runs
    (more than the capacity: those past it are counted, not written)."""
    n = gidx.shape[0]
    n_az = s2.shape[0] // 2
    n_e = eq.shape[0]
    inv = n_az / (2.0 * math.pi)
    most = 0
    for i in range(n):
        most = max(most, new_start[i + 1] - new_start[i])
    cand, g, al, be, yy, xx, ph, k0a, k1a, best, idx, won, fi, fe = _scratch(n_az, n_az + most)
    colwin, colcnt, colrow, mark = _rows(n_side, n_az, n_e)
    cap = out_lengths.shape[0]
    fe[n_az] = -2
    run_e = np.zeros(n_az + 1, np.int64)
    run_end = np.zeros(n_az + 1, np.int64)
    r = 0
    for i in range(n):
        row = gidx[i] // n_side
        col = gidx[i] % n_side
        nc = 0
        if colrow[col] == row - 1:
            for w in range(colcnt[col]):
                cand[nc] = colwin[col, w]
                nc += 1
        for w in range(new_start[i], new_start[i + 1]):
            cand[nc] = new_ids[w]
            nc += 1
        x = px[i]
        y = py[i]
        z = pz[i]
        x0 = exc_start[i]
        x1 = exc_start[i + 1]
        nr = 0
        if x0 == x1:  # no exception (most points): the fold (and the table's reset) in a pass on vector lanes, then
            # the runs and the winners in one pass over the bins, and the winners kept without a branch
            _spans(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx)
            cand[nc] = -1  # (the edge of "no candidate")
            for j in range(nc + 1):
                won[j] = False
            for k in range(n_az):
                j = _fold(n_az, best, idx, k, k + n_az)
                fi[k] = j if j >= 0 else nc
                best[k] = 0.0
                best[k + n_az] = 0.0
                idx[k] = -1
                idx[k + n_az] = -1
            prev = -2
            for k in range(n_az):
                jj = fi[k]
                won[jj] = True
                e = cand[jj]
                nr += e != prev  # a new run where the edge changes (no branch)
                run_e[nr - 1] = e
                run_end[nr - 1] = k + 1
                prev = e
            m = 0
            for j in range(nc):  # (k0a is free again: scratch)
                k0a[m] = cand[j]
                m += won[j]
            for w in range(m):
                colwin[col, w] = k0a[w]
            colcnt[col] = m
        else:
            _envelope(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx, fi, fe)
            _apply_exceptions(x0, x1, exc_bin, exc_len, exc_edge, fi, fe)
            for k in range(n_az):  # the runs, with no branch: each bin rewrites its run's slot, a run's last moves on
                e = fe[k]
                run_e[nr] = e
                run_end[nr] = k + 1
                nr += fe[k + 1] != e  # (fe[n_az] = −1 − 1: never an edge)
            _keep_winners(i, col, cand, nc, n_az, fi, won, x0, x1, exc_edge, mark, colwin, colcnt)
        if r + nr <= cap:
            prev = 0
            for q in range(nr):
                out_edges[r + q] = run_e[q]
                out_lengths[r + q] = run_end[q] - prev
                prev = run_end[q]
        r += nr
        out_counts[i] = nr
        colrow[col] = row
    return r


@njit(cache=True, fastmath=False, error_model="numpy")
def encode(eq, px, py, pz, gidx, n_side, s2, c2, run_counts, run_lengths, run_edges, new_start, new_ids, exc_start,  # type: ignore[no-untyped-def]
           exc_bin, exc_len, exc_edge):  # pragma: no cover - compiled
    """A tile's streams (into ``new_*``, ``exc_*``; capacity: one new edge per run) from its runs; returns (new
    edges, exceptions), with exceptions −1 where ``exc_*`` had too little room."""
    n = gidx.shape[0]
    n_az = s2.shape[0] // 2
    n_e = eq.shape[0]
    inv = n_az / (2.0 * math.pi)
    most = 0
    for i in range(n):
        most = max(most, run_counts[i])
    cand, g, al, be, yy, xx, ph, k0a, k1a, best, idx, won, fi, fe = _scratch(n_az, n_az + most)
    colwin, colcnt, colrow, mark = _rows(n_side, n_az, n_e)
    seen = np.full(n_e, -1, np.int64)
    truth = np.zeros(n_az, np.int64)
    nn = 0
    nx = 0
    r = 0
    for i in range(n):
        row = gidx[i] // n_side
        col = gidx[i] % n_side
        k = 0
        for _ in range(run_counts[i]):
            for kk in range(run_lengths[r]):
                truth[k + kk] = run_edges[r]
            k += run_lengths[r]
            r += 1
        nc = 0
        if colrow[col] == row - 1:
            for w in range(colcnt[col]):
                e = colwin[col, w]
                cand[nc] = e
                seen[e] = i
                nc += 1
        new_start[i] = nn
        for k in range(n_az):  # the edges new at this point, in the order of their first bin
            e = truth[k]
            if e >= 0 and seen[e] != i:
                seen[e] = i
                new_ids[nn] = e
                cand[nc] = e
                nn += 1
                nc += 1
        new_start[i + 1] = nn
        x = px[i]
        y = py[i]
        z = pz[i]
        _envelope(eq, x, y, z, cand, nc, s2, c2, inv, n_az, g, al, be, yy, xx, ph, k0a, k1a, best, idx, fi, fe)
        exc_start[i] = nx
        k = 0
        while k < n_az:  # maximal ranges of wrong bins that belong to one edge
            if fe[k] != truth[k]:
                k2 = k
                while k2 + 1 < n_az and fe[k2 + 1] != truth[k2 + 1] and truth[k2 + 1] == truth[k]:
                    k2 += 1
                if nx >= exc_bin.shape[0]:
                    return nn, -1  # (the caller gives more room)
                exc_bin[nx] = k
                exc_len[nx] = k2 - k + 1
                exc_edge[nx] = truth[k]
                nx += 1
                k = k2 + 1
            else:
                k += 1
        exc_start[i + 1] = nx
        _apply_exceptions(exc_start[i], nx, exc_bin, exc_len, exc_edge, fi, fe)
        _keep_winners(i, col, cand, nc, n_az, fi, won, exc_start[i], nx, exc_edge, mark, colwin, colcnt)
        colrow[col] = row
    return nn, nx
