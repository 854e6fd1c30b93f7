"""Runs from the neighbours' winners: the coding that tile format 3 adopted, measured with three neighbour sets.

Format 3 (docs/tile-format.md §9, ``core/tiles/envelope.py``) is the ``up`` set, with its arithmetic fixed to the bit
(its bins' sines and cosines from a stated polynomial, not numpy's); this benchmark keeps the three sets side by
side, with numpy's sines, to compare them.

Every boundary is the highest edge at each azimuth, and neighbouring points see mostly the same edges. So a decoder
that has decoded the points of the row above can predict a point's whole boundary: the *envelope* (the highest at
every bin) of the edges that won a bin at those neighbours, plus the few edges that are new at this point. The tile
would then store, per point, only its new edges and the bins where the envelope is wrong (exceptions: near-ties
that the quantised geometry decides the other way, bins at a segment's end, edges the kernel's silhouette test left
out). Run ends, run edges and run counts are not stored at all.

This benchmark measures that coding on archives that ``shadowmatch build`` wrote (any format), against the runs the
archive stores:

* new edges, exception runs and candidate edges per point, for three neighbour sets: ``3up`` (the three points of
  the row above: a whole row can be decoded at once), ``up-left`` (the point above and the one before), ``up``;
* bytes per boundary: the tile's body (mask, ground heights, edge table, then the new streams) compressed as one
  zstd frame at the build's level, against the stored body (its current format) compressed the same way;
* the time of a compiled decoder of the new streams (zstd, the envelope, the exceptions, elevations through the
  float32 arctangent) against ``decode_tile(...).el_deg`` of the same payloads in the same process, best of three;
* every tile's bins decoded from the new streams equal its stored runs' bins (checked; a mismatch stops the run).

The envelope uses the arithmetic that tile format 2 specifies for its prediction (the float32 arctangent of each
segment end, the line ``α, β`` in quanta), the bin centres' sines and cosines from numpy, and ties go to the
earlier candidate; a format built on it must fix all of that to the bit (docs/tile-format.md §6).

``--numpy`` also decodes ``3up`` with numpy a row at a time (what a client without numba would run) and checks its
values against the compiled decoder's.

Usage: ``python benchmarks/envelope_coding.py ARCHIVE.pmtiles [...] [--every K] [--neighbours 3up,up-left,up]
[--numpy]``
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import zstandard

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

NEIGHBOURS = {"3up": 0, "up-left": 1, "up": 2}
PAD = 16

from numba import njit  # noqa: E402

from shadowmatch.core.errors import ShadowMatchError  # noqa: E402
from shadowmatch.core.tiles import runpredict  # noqa: E402
from shadowmatch.core.tiles._runpredict_kernels import atan2_poly, wrap  # noqa: E402
from shadowmatch.core.tiles.envelope import _segments  # noqa: E402
from shadowmatch.worker.build import BUILD_ZSTD_LEVEL  # noqa: E402
from shadowmatch.worker.runmerge_kernel import coef  # noqa: E402


@njit(cache=True)
def _neighbour(mode, q, row, col):  # pragma: no cover - compiled
    """The q-th neighbour (row, col) of a point in neighbour set ``mode``; row −1 when there is none."""
    if mode == 0:
        if q < 3:
            return row - 1, col + q - 1
    elif mode == 1:
        if q == 0:
            return row - 1, col
        if q == 1:
            return row, col - 1
    elif q == 0:
        return row - 1, col
    return -1, 0


@njit(cache=True, fastmath=False, error_model="numpy")
def envelope_code(mode, eq, px, py, pz, gidx, n_side, s2, c2, encode, want_bins, bins, new_start, new_ids, exc_start,
                  exc_bin, exc_len, exc_edge, out_bins, out_t, stats):  # pragma: no cover - compiled
    """Encode (``encode``: from the true ``bins``, fill ``new_*`` and ``exc_*``) or decode (from them, fill
    ``out_t``, the tan(el) of every bin as float32, and with ``want_bins`` ``out_bins``) a tile's points in index order.
    ``eq, px, py, pz`` in quanta as format 2's prediction takes them; ``s2, c2`` the bins' sines and cosines twice.
    ``stats``: [candidate bins, candidates]."""
    n = gidx.shape[0]
    n_az = s2.shape[0] // 2
    n_e = eq.shape[0]
    inv = n_az / (2.0 * math.pi)
    pos = np.full(n_side * n_side, -1, np.int64)
    for i in range(n):
        pos[gidx[i]] = i
    win_start = np.zeros(n + 1, np.int64)
    win = np.empty(n * n_az + 1, np.int64)
    stamp = np.full(n_e, -1, np.int64)
    cmax = n_e + PAD
    cand = np.zeros(cmax, np.int64)
    g = np.zeros((6, cmax))
    al = np.zeros(cmax)
    be = np.zeros(cmax)
    yy = np.zeros(2 * cmax, np.float32)
    xx = np.zeros(2 * cmax, np.float32)
    ph = np.zeros(2 * cmax, np.float32)
    k0a = np.zeros(cmax, np.int64)
    k1a = np.zeros(cmax, np.int64)
    best = np.zeros(2 * n_az)
    idx = np.full(2 * n_az, -1, np.int64)
    won = np.zeros(cmax, np.bool_)
    fi = np.zeros(n_az, np.int64)
    nn = 0
    nx = 0
    for i in range(n):
        row = gidx[i] // n_side
        col = gidx[i] % n_side
        nc = 0
        for q in range(3):
            rr, cc = _neighbour(mode, q, row, col)
            if rr < 0 or cc < 0 or cc >= n_side:
                continue
            j = pos[rr * n_side + cc]
            if j < 0:
                continue
            if mode == 2 and not encode:  # one neighbour: its winners are distinct, nothing to merge
                for w in range(win_start[j], win_start[j + 1]):
                    cand[nc] = win[w]
                    nc += 1
                continue
            for w in range(win_start[j], win_start[j + 1]):
                e = win[w]
                if stamp[e] != i:
                    stamp[e] = i
                    cand[nc] = e
                    nc += 1
        if encode:
            new_start[i] = nn
            for k in range(n_az):
                e = bins[i, k]
                if e >= 0 and stamp[e] != i:
                    stamp[e] = i
                    new_ids[nn] = e
                    nn += 1
            new_start[i + 1] = nn
        for w in range(new_start[i], new_start[i + 1]):
            cand[nc] = new_ids[w]
            nc += 1
        ncp = (nc + PAD - 1) // PAD * PAD
        x = px[i]
        y = py[i]
        z = pz[i]
        for j in range(nc):
            e = cand[j]
            g[0, j] = eq[e, 0] - x
            g[1, j] = eq[e, 1] - y
            g[2, j] = eq[e, 2] - z
            g[3, j] = eq[e, 3] - x
            g[4, j] = eq[e, 4] - y
            g[5, j] = eq[e, 5] - z
        for j in range(nc, ncp):
            for r in range(6):
                g[r, j] = 0.0
        for j in range(ncp):  # the line of every candidate (format 2's α, β), on vector lanes
            ax = g[0, j]
            ay = g[1, j]
            ha = g[2, j]
            bx = g[3, j]
            by = g[4, j]
            hb = g[5, j]
            ex = bx - ax
            ey = by - ay
            dz = hb - ha
            c = ax * ey - ay * ex
            ok = abs(c) >= 1e-12 and (ha > 0.0 or hb > 0.0)
            r = 1.0 / (c if ok else 1.0)
            al[j] = (ha * ey - dz * ay) * r if ok else 0.0
            be[j] = (dz * ax - ha * ex) * r if ok else 0.0
            yy[j] = np.float32(ax)
            xx[j] = np.float32(ay)
            yy[ncp + j] = np.float32(bx)
            xx[ncp + j] = np.float32(by)
        for j in range(2 * ncp):
            ph[j] = atan2_poly(yy[j], xx[j])
        for j in range(ncp):  # the bins whose centres lie between the two ends' azimuths
            p0 = np.float64(ph[j])
            p1 = np.float64(ph[ncp + j])
            cw = wrap(p1 - p0, -math.pi)
            nu = p0 if cw >= 0.0 else p1
            fa = nu + abs(cw)
            k0 = math.ceil(nu * inv - 0.5)
            sh = n_az if k0 < 0 else 0
            k0a[j] = k0 + sh
            k1a[j] = math.floor(fa * inv - 0.5) + sh
        for k in range(2 * n_az):
            best[k] = 0.0
            idx[k] = -1
        tot = 0
        for j in range(nc):
            a = al[j]
            b = be[j]
            if a == 0.0 and b == 0.0:
                continue
            tot += k1a[j] - k0a[j] + 1
            k0u = np.uint64(k0a[j])  # unsigned: no wrap-around of negative indices in the loop
            for kk in range(k1a[j] - k0a[j] + 1):
                k = k0u + np.uint64(kk)
                t = a * s2[k] + b * c2[k]
                u = t > best[k]
                best[k] = t if u else best[k]
                idx[k] = j if u else idx[k]
        stats[0] += tot
        stats[1] += nc
        for k in range(n_az):  # the two turns folded, ties to the earlier candidate
            b1 = best[k]
            b2 = best[k + n_az]
            i1 = idx[k]
            i2 = idx[k + n_az]
            u = (b2 > b1) | ((b2 == b1) & (i2 >= 0) & ((i1 < 0) | (i2 < i1)))
            fi[k] = i2 if u else i1
            out_t[i, k] = np.float32(b2 if u else b1)
        if encode or want_bins:
            for k in range(n_az):
                jj = fi[k]
                out_bins[i, k] = cand[jj] if jj >= 0 else -1
        if encode:
            exc_start[i] = nx
            k = 0
            while k < n_az:
                if out_bins[i, k] != bins[i, k]:
                    k2 = k
                    while k2 + 1 < n_az and out_bins[i, k2 + 1] != bins[i, k2 + 1] and bins[i, k2 + 1] == bins[i, k]:
                        k2 += 1
                    exc_bin[nx] = k
                    exc_len[nx] = k2 - k + 1
                    exc_edge[nx] = bins[i, k]
                    nx += 1
                    k = k2 + 1
                else:
                    k += 1
            exc_start[i + 1] = nx
        for w in range(exc_start[i], exc_start[i + 1]):
            e = exc_edge[w]
            tv = 0.0
            for k in range(exc_bin[w], exc_bin[w] + exc_len[w]):
                if want_bins or encode:
                    out_bins[i, k] = e
                fi[k] = -1
                if e >= 0:  # the exception's own edge at this bin (the decoder's line)
                    ea, eb, _, _ = coef(eq, e, x, y, z)
                    tv = max(0.0, ea * s2[k] + eb * c2[k])
                out_t[i, k] = np.float32(tv)
        for j in range(nc):
            won[j] = False
        for k in range(n_az):
            if fi[k] >= 0:
                won[fi[k]] = True
        m = win_start[i]  # this point's winners, for the points below it
        for j in range(nc):
            if won[j]:
                stamp[cand[j]] = -2 - i
                win[m] = cand[j]
                m += 1
        for w in range(exc_start[i], exc_start[i + 1]):
            e = exc_edge[w]
            if e >= 0 and stamp[e] != -2 - i:
                stamp[e] = -2 - i
                win[m] = e
                m += 1
        win_start[i + 1] = m
    return nn, nx


def _planes(v: Any) -> bytes:
    from shadowmatch.core.tiles.tileformat import _planes as planes

    return planes(np.asarray(v, dtype=np.uint64), 2)


def _ids(v: Any, n_edges: int) -> bytes:
    return np.asarray(v, dtype="<u2").tobytes() if n_edges >= 256 else _planes(v)


class Coded:
    """One tile coded by the envelope: its streams, its body, its stats."""

    def __init__(self, tb: Any, mode: int, level: int) -> None:
        from shadowmatch.core.tiles.tileformat import _body_sections

        self.tb = tb
        self.mode = mode
        self.eq, self.px, self.py, self.pz = runpredict.tile_inputs(tb)
        n_az = tb.n_az
        th = (np.arange(n_az) + 0.5) * 2.0 * np.pi / n_az
        self.s, self.c = np.sin(th), np.cos(th)
        self.s2, self.c2 = np.r_[self.s, self.s], np.r_[self.c, self.c]
        self.gidx = np.flatnonzero(tb.outdoor.reshape(-1)).astype(np.int64)
        n = len(self.gidx)
        bins = np.repeat(tb.run_edges, tb.run_lengths).reshape(n, n_az).astype(np.int64)
        cap = n * n_az + 1
        self.ns = np.zeros(n + 1, np.int64)
        self.ni = np.empty(cap, np.int64)
        self.xs = np.zeros(n + 1, np.int64)
        self.xb = np.empty(cap, np.int64)
        self.xl = np.empty(cap, np.int64)
        self.xe = np.empty(cap, np.int64)
        self.stats = np.zeros(2, np.int64)
        out_b, out_t = np.empty((n, n_az), np.int64), np.empty((n, n_az), np.float32)
        self.n_new, self.n_exc = envelope_code(
            mode, self.eq, self.px, self.py, self.pz, self.gidx, tb.points_per_side, self.s2, self.c2, True, True, bins,
            self.ns, self.ni, self.xs, self.xb, self.xl, self.xe, out_b, out_t, self.stats)
        if not np.array_equal(out_b, bins):
            raise SystemExit(f"tile {tb.tile}: the encoder's bins are not the stored ones")
        # only what a tile would hold (a whole archive's worth stays in memory)
        self.ni = self.ni[:self.n_new].copy()
        self.xb, self.xl, self.xe = (a[:self.n_exc].copy() for a in (self.xb, self.xl, self.xe))
        n_edges = len(self.eq)
        streams = (_planes(np.diff(self.ns)) + _ids(self.ni, n_edges) + _planes(np.diff(self.xs)) + _planes(self.xb)
                   + _planes(self.xl) + _ids(self.xe + 1, n_edges))
        sections = dict(_body_sections(tb, 2)[0])
        common = sections["outdoor mask"] + sections["ground heights"] + sections["edge table"]
        z = zstandard.ZstdCompressor(level=level)
        self.body = z.compress(common + streams)
        self.body_current = {}
        for v, names in ((1, ("run counts", "run lengths", "run edges")),
                         (2, ("run counts", "prediction frame", "run-end residuals", "run edges"))):
            sec = sections if v == 2 else dict(_body_sections(tb, v)[0])
            self.body_current[v] = len(z.compress(common + b"".join(sec[name] for name in names)))

    def decode(self, want_bins: bool = False) -> tuple[Any, Any]:
        """(bins or None, elevations [deg] as float32) from the compressed body, as a decoder would."""
        from shadowmatch.core.tiles.fastatan import atan_deg_inplace

        zstandard.ZstdDecompressor().decompress(self.body)
        n, n_az = len(self.gidx), self.tb.n_az
        out_b = np.empty((n, n_az) if want_bins else (1, 1), np.int64)
        out_t = np.empty((n, n_az), np.float32)
        envelope_code(self.mode, self.eq, self.px, self.py, self.pz, self.gidx, self.tb.points_per_side, self.s2,
                      self.c2, False, want_bins, out_b, self.ns, self.ni, self.xs, self.xb, self.xl, self.xe, out_b,
                      out_t, np.zeros(2, np.int64))
        return (out_b if want_bins else None), atan_deg_inplace(out_t)


def _lines(eq: Any, e: Any, x: Any, y: Any, z: Any) -> tuple[Any, Any, Any, Any]:
    """(α, β, and the two ends' float32 azimuths) of edges ``e`` seen from points (x, y, z), as the compiled decoder
    computes them (α = β = 0 for a degenerate line or an edge below the point)."""
    g = eq[e]
    ax, ay, ha = g[:, 0] - x, g[:, 1] - y, g[:, 2] - z
    bx, by, hb = g[:, 3] - x, g[:, 4] - y, g[:, 5] - z
    ex, ey, dz = bx - ax, by - ay, hb - ha
    cross = ax * ey - ay * ex
    ok = (np.abs(cross) >= 1e-12) & ((ha > 0.0) | (hb > 0.0))
    r = 1.0 / np.where(ok, cross, 1.0)
    al = np.where(ok, (ha * ey - dz * ay) * r, 0.0)
    be = np.where(ok, (dz * ax - ha * ex) * r, 0.0)
    return al, be, runpredict.atan2_poly(ax, ay), runpredict.atan2_poly(bx, by)


def decode_numpy(c: Coded) -> Any:
    """The tile's tan(el) as float32 (n, n_az), decoded with numpy a row at a time (no numba): the same values as
    :meth:`Coded.decode`'s compiled decoder (``3up`` only: each row needs only the row above)."""
    eq, n_side, n_az, n_e = c.eq, c.tb.points_per_side, c.tb.n_az, len(c.eq)
    n = len(c.gidx)
    inv = n_az / (2.0 * np.pi)
    pos = np.full(n_side * n_side, -1, np.int64)
    pos[c.gidx] = np.arange(n)
    rows, cols = c.gidx // n_side, c.gidx % n_side
    out_t = np.zeros((n, n_az), np.float32)
    win_len = np.zeros(n, np.int64)  # each decoded point's winners: allwin[win_off : win_off + win_len]
    win_off = np.zeros(n, np.int64)
    allwin = np.zeros(0, np.int64)
    for r in np.unique(rows):
        pts = np.flatnonzero(rows == r)
        nb = np.full((len(pts), 3), -1, np.int64)  # up-left, up, up-right
        if r > 0:
            for q in range(3):
                cc = cols[pts] + q - 1
                inside = (cc >= 0) & (cc < n_side)
                nb[inside, q] = pos[(r - 1) * n_side + cc[inside]]
        nbf = nb.reshape(-1)
        has = nbf >= 0
        owner, idx = _segments(np.where(has, win_off[np.maximum(nbf, 0)], 0),
                               np.where(has, win_len[np.maximum(nbf, 0)], 0))
        ref_pt = np.repeat(np.arange(len(pts)), 3)[owner]
        ref_e = allwin[idx]
        _, first = np.unique(ref_pt * n_e + ref_e, return_index=True)  # each edge once, where it first comes
        first.sort()
        new_pt, new_idx = _segments(c.ns[pts], c.ns[pts + 1] - c.ns[pts])
        cpt = np.concatenate([ref_pt[first], new_pt])
        ce = np.concatenate([ref_e[first], c.ni[new_idx]])
        order = np.lexsort((np.arange(len(cpt)), np.r_[np.zeros(len(first), np.int64), np.ones(len(new_pt), np.int64)],
                            cpt))  # by point: its neighbours' edges, then its new ones
        cpt, ce = cpt[order], ce[order]
        counts = np.bincount(cpt, minlength=len(pts))
        cpos = np.arange(len(cpt)) - np.repeat(np.cumsum(counts) - counts, counts)  # order within the point
        al, be, p0, p1 = _lines(eq, ce, c.px[pts][cpt], c.py[pts][cpt], c.pz[pts][cpt])
        cw = runpredict._wrap(p1 - p0, -np.pi)
        near = np.where(cw >= 0.0, p0, p1)
        k0 = np.ceil(near * inv - 0.5).astype(np.int64)
        span = np.where((al != 0.0) | (be != 0.0),
                        np.maximum(np.floor((near + np.abs(cw)) * inv - 0.5).astype(np.int64) - k0 + 1, 0), 0)
        own, _ = _segments(np.zeros(len(span), np.int64), span)
        k = (np.repeat(k0, span) + np.arange(len(own)) - np.repeat(np.cumsum(span) - span, span)) % n_az
        t = al[own] * c.s[k] + be[own] * c.c[k]
        keep = t > 0.0
        own, k, t = own[keep], k[keep], t[keep]
        cell = cpt[own] * n_az + k
        o = np.lexsort((cpos[own], -t, cell))  # per (point, bin): the highest, ties to the earlier candidate
        firsts = np.r_[True, cell[o][1:] != cell[o][:-1]]
        winner = np.full(len(pts) * n_az, -1, np.int64)
        tv = np.zeros(len(pts) * n_az)
        winner[cell[o][firsts]] = own[o][firsts]
        tv[cell[o][firsts]] = t[o][firsts]
        x_pt, x_idx = _segments(c.xs[pts], c.xs[pts + 1] - c.xs[pts])
        if len(x_idx):  # the exceptions: their bins on their own edge
            b_of, bins = _segments(c.xb[x_idx], c.xl[x_idx])
            xp, xe = x_pt[b_of], c.xe[x_idx][b_of]
            cells = xp * n_az + bins
            winner[cells] = -1
            ea, eb, _, _ = _lines(eq, np.maximum(xe, 0), c.px[pts][xp], c.py[pts][xp], c.pz[pts][xp])
            tv[cells] = np.where(xe >= 0, np.maximum(0.0, ea * c.s[bins] + eb * c.c[bins]), 0.0)
        won = np.unique(winner[winner >= 0])  # the candidates that keep a bin, in candidate order
        w_pt, w_e = cpt[won], ce[won]
        if len(x_idx):  # then the exceptions' edges that are not among them
            xk = xp * n_e + xe
            extra = xk[(xe >= 0) & ~np.isin(xk, w_pt * n_e + w_e)]
            _, fx = np.unique(extra, return_index=True)
            fx.sort()
            w_pt = np.concatenate([w_pt, extra[fx] // n_e])
            w_e = np.concatenate([w_e, extra[fx] % n_e])
            o2 = np.lexsort((np.arange(len(w_pt)), w_pt))
            w_pt, w_e = w_pt[o2], w_e[o2]
        out_t[pts] = tv.reshape(len(pts), n_az).astype(np.float32)
        counts = np.bincount(w_pt, minlength=len(pts))
        win_off[pts] = len(allwin) + np.cumsum(counts) - counts
        win_len[pts] = counts
        allwin = np.concatenate([allwin, w_e])
    return out_t


def measure(path: Path, every: int, modes: list[str], level: int, with_numpy: bool = False) -> None:
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.fastatan import atan_deg_inplace
    from shadowmatch.core.tiles.tileformat import _read_boundaries, decode_tile, read_header

    with ArchiveReader(path) as r:
        payloads = [p for i, (_, p) in enumerate(r.iter_payloads()) if i % every == 0 and read_header(p).n_outdoor]
    if not payloads:
        print(f"{path}: no tile with an outdoor point (every {every})")
        return
    version = read_header(payloads[0]).version
    n = sum(read_header(p).n_outdoor for p in payloads)
    tbs = [_read_boundaries(p) for p in payloads]
    runs = sum(len(t.run_lengths) for t in tbs)
    print(f"{path}: {len(payloads)} tiles (every {every}), format {version}, {n} boundaries, {runs / n:.1f} runs per "
          f"boundary, {sum(len(p) for p in payloads) / n:.2f} B per boundary as stored")
    for name in modes:
        coded = [Coded(tb, NEIGHBOURS[name], level) for tb in tbs]
        for c in coded:
            b, _ = c.decode(want_bins=True)
            if not np.array_equal(b, np.repeat(c.tb.run_edges, c.tb.run_lengths).reshape(b.shape)):
                raise SystemExit(f"tile {c.tb.tile}: decoded bins differ from the stored runs")
        rounds = []
        for _ in range(3):
            t0 = time.process_time()
            for c in coded:
                c.decode()
            t_env = time.process_time() - t0
            t0 = time.process_time()
            for p in payloads:
                _ = decode_tile(p).el_deg
            rounds.append((t_env, time.process_time() - t0))
        env_s = min(t for t, _ in rounds)
        cur_s = min(t for _, t in rounds)
        b1 = sum(c.body_current[1] for c in coded) / n
        b2 = sum(c.body_current[2] for c in coded) / n
        be = sum(len(c.body) for c in coded) / n
        print(f"  {name:8s} new edges {sum(c.n_new for c in coded) / n:5.2f}/pt, exception runs "
              f"{sum(c.n_exc for c in coded) / n:.3f}/pt, candidates {sum(c.stats[1] for c in coded) / n:5.1f}/pt "
              f"({sum(c.stats[0] for c in coded) / n:.0f} bins); body B/boundary: format 1 {b1:.2f}, format 2 {b2:.2f}, "
              f"envelope {be:.2f} ({be / b2:.2f}x format 2); decode elevations /s: envelope {n / env_s:,.0f}, "
              f"decode_tile {n / cur_s:,.0f} ({cur_s / env_s:.2f}x)")
        if with_numpy and name == "3up":  # once (it is slow), against the compiled decoder's values
            t_np = 0.0
            for c in coded:
                t0 = time.process_time()
                t = decode_numpy(c)
                t_np += time.process_time() - t0
                if not np.array_equal(atan_deg_inplace(t), c.decode()[1]):
                    raise SystemExit(f"tile {c.tb.tile}: the numpy decoder differs from the compiled one")
            print(f"           numpy decoder, a row at a time: {n / t_np:,.0f}/s (the same values as the compiled one)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("archives", type=Path, nargs="+")
    ap.add_argument("--every", type=int, default=1, help="every K-th tile of each archive (default: every tile)")
    ap.add_argument("--neighbours", default="3up,up-left,up", help=f"neighbour sets, of {', '.join(NEIGHBOURS)}")
    ap.add_argument("--numpy", action="store_true", help="also decode 3up with numpy, a row at a time (slow)")
    ap.add_argument("--level", type=int, default=BUILD_ZSTD_LEVEL,
                    help=f"zstd level of every body (default: the build's, {BUILD_ZSTD_LEVEL})")
    args = ap.parse_args()
    modes = [m for m in args.neighbours.split(",") if m]
    bad = [m for m in modes if m not in NEIGHBOURS]
    if bad or not modes or args.every < 1:
        print(f"--neighbours takes {', '.join(NEIGHBOURS)}; --every at least 1", file=sys.stderr)
        return 2
    for p in args.archives:
        if not p.is_file():
            print(f"{p}: no such file", file=sys.stderr)
            return 2
        try:
            measure(p, args.every, modes, args.level, args.numpy)
        except ShadowMatchError as exc:  # not an archive, or a corrupt tile
            print(exc, file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
