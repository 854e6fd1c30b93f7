"""A point's boundary predicted from the point above it: what tile format version 3 stores instead of runs.

Seen from a point, the boundary is the highest edge at each azimuth, and the point one row up (one grid step
north) sees mostly the same edges. So a decoder that has decoded the point above predicts the whole boundary: the
*envelope* (the highest line at every bin) of the edges that won a bin there, its *winners*, plus the few edges
that are new at this point, which the tile stores. Where the envelope is wrong (near-ties that the quantised
geometry decides the other way, bins at a segment's end, edges that the kernel's silhouette test left out), the
tile stores an *exception*: a range of bins and the edge (or open sky) that they belong to. Run lengths, run
edges and run counts are not stored at all (docs/tile-format.md §9).

The envelope must come out the same in every decoder, to the bit: a comparison that went the other way at a
near-tie would give a bin the other edge, and that edge would then be a winner (or not) for the point below. So
it is defined, like format 2's prediction (:mod:`shadowmatch.core.tiles.runpredict`), on the tile's integers in
quanta, the prediction frame's positions, format 2's float32 arctangent, and ``+ − × ÷``, comparisons, ``floor``
and ``ceil`` in binary64 in a stated order; the bins' sines and cosines come from a stated polynomial
(:func:`bin_sincos`), not from a math library's ``sin``.

This module holds the numpy implementation (a row of points at a time: each row needs only the row above) and
the dispatch to the compiled one (``_envelope_kernels.py``, numba, the same values to the bit).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.tiles.compiled import kernels
from shadowmatch.core.tiles.edges import runs_from_bin_edges
from shadowmatch.core.tiles.runpredict import _wrap, atan2_poly

__all__ = ["EnvelopeStreams", "bin_sincos", "decode", "encode"]

_SIN = (-1.0 / 6, 1.0 / 120, -1.0 / 5040, 1.0 / 362880, -1.0 / 39916800, 1.0 / 6227020800,
        -1.0 / 1307674368000, 1.0 / 355687428096000)
"""sin d ≈ d + d·z·(s1 + z·(s2 + … + z·s8)), z = d², the Taylor coefficients −1/3!, 1/5!, … −1/15!, 1/17! as the
float64 nearest to each quotient (as every language's float64 division of the two integers gives it)."""
_COS = (-1.0 / 2, 1.0 / 24, -1.0 / 720, 1.0 / 40320, -1.0 / 3628800, 1.0 / 479001600, -1.0 / 87178291200,
        1.0 / 20922789888000, -1.0 / 6402373705728000)
"""cos d ≈ 1 + z·(c1 + z·(c2 + … + z·c9)): −1/2!, 1/4!, … 1/16!, −1/18!."""


@functools.lru_cache(maxsize=8)
def bin_sincos(n_az: int) -> tuple[F64, F64]:
    """sin θ and cos θ [float64] of the bin centres θ_k = (k + ½)·2π/n_az, from the polynomial of
    docs/tile-format.md §9 (the same bits in every decoder; within 2 ulp of the exact values): the angle's nearest
    multiple of π/2 by integer arithmetic, the rest ``d`` (|d| ≤ π/4) as ``(r / n_az)·(π/4)``, then the Taylor
    polynomials of sin d and cos d in Horner's order, and the quadrant's signs and swap (read-only)."""
    w = 4 * np.arange(n_az, dtype=np.int64) * 2 + 4  # θ in units of π/(4·n_az): 4·(2k + 1)
    q = (w + n_az) // (2 * n_az)  # the nearest multiple of π/2 (ties upwards)
    r = w - 2 * n_az * q  # in [−n_az, n_az)
    d = (r.astype(np.float64) / float(n_az)) * (math.pi / 4)
    z = d * d
    ps = np.full(n_az, _SIN[-1])
    for c in _SIN[-2::-1]:
        ps = ps * z + c
    s = d + (d * z) * ps
    pc = np.full(n_az, _COS[-1])
    for c in _COS[-2::-1]:
        pc = pc * z + c
    c_ = 1.0 + z * pc
    quad = q % 4
    sin_t = np.select([quad == 0, quad == 1, quad == 2], [s, c_, -s], -c_)
    cos_t = np.select([quad == 0, quad == 1, quad == 2], [c_, -s, -c_], s)
    sin_t.flags.writeable = False
    cos_t.flags.writeable = False
    return sin_t, cos_t


@dataclass(frozen=True, eq=False)
class EnvelopeStreams:
    """What a version 3 tile stores per point instead of runs (int64 arrays): ``new_counts`` (n_points,) and
    ``new_edges`` (their sum,) the edges new at each point; ``exc_counts`` (n_points,) and per exception its first
    bin ``exc_bin``, its length in bins ``exc_len`` and its edge ``exc_edge`` (−1: open sky)."""

    new_counts: I64
    new_edges: I64
    exc_counts: I64
    exc_bin: I64
    exc_len: I64
    exc_edge: I64


def _lines(eq: F64, e: I64, x: F64, y: F64, z: F64) -> tuple[F64, F64, F64, F64]:
    """(α, β, the near end's azimuth ν, the span |W(φ1 − φ0, −π)|) of edges ``e`` seen from points (x, y, z) in
    quanta (§9's candidate terms; α = β = 0 for a line through the point or an edge with no end above it)."""
    g = eq[e]
    ax, ay, ha = g[:, 0] - x, g[:, 1] - y, g[:, 2] - z
    bx, by, hb = g[:, 3] - x, g[:, 4] - y, g[:, 5] - z
    ex, ey, dz = g[:, 3] - g[:, 0], g[:, 4] - g[:, 1], g[:, 5] - g[:, 2]
    cross = ax * ey - ay * ex
    ok = (np.abs(cross) >= 1e-12) & ((ha > 0.0) | (hb > 0.0))
    r = 1.0 / np.where(ok, cross, 1.0)
    al = np.where(ok, (ha * ey - dz * ay) * r, 0.0)
    be = np.where(ok, (dz * ax - ha * ex) * r, 0.0)
    p0 = atan2_poly(ax, ay)
    p1 = atan2_poly(bx, by)
    w = _wrap(p1 - p0, -math.pi)
    return al, be, np.where(w >= 0.0, p0, p1), np.abs(w)


def _segments(starts: I64, lengths: I64) -> tuple[I64, I64]:
    """(owner, index) of every element of the concatenated ranges ``[starts[i], starts[i] + lengths[i])``."""
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    owner = np.repeat(np.arange(len(lengths)), lengths)
    offset = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    return owner, np.repeat(starts, lengths) + offset


def _starts(counts: I64) -> I64:
    return np.cumsum(counts) - counts


class _Rows:
    """The numpy coder's state: the winners of the last decoded row's points, for the row below it (a point's
    candidates come from the point above only, so older rows are dropped: one row's worth, whatever the tile)."""

    def __init__(self, n: int) -> None:
        self.win_len = np.zeros(n, np.int64)  # (offsets into ``last``: valid for the last row's points)
        self.win_off = np.zeros(n, np.int64)
        self.last_pts = np.zeros(0, np.int64)
        self.last = np.zeros(0, np.int64)

    def winners(self, pts_above: I64) -> tuple[I64, I64]:
        """(owner among ``pts_above``' order, edge) of the winners of points ``pts_above`` (−1: none), which are
        points of the last row kept or −1."""
        has = pts_above >= 0
        j = np.maximum(pts_above, 0)
        owner, idx = _segments(np.where(has, self.win_off[j], 0), np.where(has, self.win_len[j], 0))
        return owner, self.last[idx]

    def keep(self, pts: I64, w_pt: I64, w_e: I64) -> None:
        self.win_len[self.last_pts] = 0  # (the row before is no one's row above any more)
        counts = np.bincount(w_pt, minlength=len(pts))
        self.win_off[pts] = _starts(counts)
        self.win_len[pts] = counts
        self.last_pts, self.last = pts, w_e


def _envelope_rows(eq: F64, px: F64, py: F64, pz: F64, point_index: I64, n_side: int, n_az: int,
                   true_bins: I64 | None, st: EnvelopeStreams | None) -> tuple[Any, ...]:
    """The numpy coder, a row at a time. Encoding (``true_bins`` (n, n_az), the runs' edge per bin): returns the
    streams. Decoding (``st``): returns the runs (counts, lengths, edges)."""
    n = len(point_index)
    n_e = len(eq)
    s, c = bin_sincos(n_az)
    inv = n_az / (2.0 * math.pi)
    pos = np.full(n_side * n_side, -1, np.int64)
    pos[point_index] = np.arange(n)
    rows, cols = point_index // n_side, point_index % n_side
    state = _Rows(n)
    encoding = true_bins is not None
    out_runs: list[tuple[I64, I64, I64]] = []
    new_parts: list[I64] = []
    new_counts = np.zeros(n, np.int64)
    exc_parts: list[tuple[I64, I64, I64]] = []
    exc_counts = np.zeros(n, np.int64)
    if not encoding:
        assert st is not None
        new_start = _starts(st.new_counts)
        exc_start = _starts(st.exc_counts)
    for r in np.unique(rows):
        pts = np.flatnonzero(rows == r)
        m = len(pts)
        above = np.full(m, -1, np.int64)
        if r > 0:
            above = pos[(r - 1) * n_side + cols[pts]]
        ref_pt, ref_e = state.winners(above)
        if encoding:
            assert true_bins is not None
            tb = true_bins[pts]
            cell_pt = np.repeat(np.arange(m), n_az)
            flat = tb.reshape(-1)
            real = flat >= 0
            key = cell_pt[real] * n_e + flat[real]
            uniq, first = np.unique(key, return_index=True)
            known = np.isin(uniq, ref_pt * n_e + ref_e)
            new_key = uniq[~known][np.argsort(first[~known], kind="stable")]  # in the order of their first bin
            o = np.argsort(new_key // n_e, kind="stable")
            new_pt, new_e = new_key[o] // n_e, new_key[o] % n_e
            new_counts[pts] = np.bincount(new_pt, minlength=m)
            new_parts.append(new_e)
        else:
            assert st is not None
            new_pt, idx = _segments(new_start[pts], st.new_counts[pts])
            new_e = st.new_edges[idx]
        cpt = np.concatenate([ref_pt, new_pt])
        ce = np.concatenate([ref_e, new_e])
        order = np.lexsort((np.r_[np.zeros(len(ref_pt), np.int64), np.ones(len(new_pt), np.int64)], cpt))
        cpt, ce = cpt[order], ce[order]  # by point: the winners above in their order, then the new edges
        cp = pts[cpt]
        al, be, near, span_rad = _lines(eq, ce, px[cp], py[cp], pz[cp])
        k0 = np.ceil(near * inv - 0.5).astype(np.int64)
        k1 = np.floor((near + span_rad) * inv - 0.5).astype(np.int64)
        span = np.where((al != 0.0) | (be != 0.0), np.maximum(k1 - k0 + 1, 0), 0)
        own = np.repeat(np.arange(len(span)), span)
        k = np.repeat(k0 - _starts(span), span) + np.arange(len(own))
        k[k < 0] += n_az  # (k0 ≥ −n_az/2 and a span is at most half a turn and a bin: one turn at most)
        k[k >= n_az] -= n_az
        t = al[own] * s[k] + be[own] * c[k]
        live = t > 0.0
        own, k, t = own[live], k[live], t[live]
        cell = cpt[own] * n_az + k
        top = np.zeros(m * n_az)  # per (point, bin): the highest t, then of those the earliest candidate
        np.maximum.at(top, cell, t)
        high = t == top[cell]
        first = np.full(m * n_az, len(cpt), np.int64)
        np.minimum.at(first, cell[high], own[high])  # (own: the row's candidates, point by point in their order)
        winner = np.where(first < len(cpt), first, -1)  # index into the row's candidates
        edge = np.r_[ce, -1][winner]  # (−1: the appended open sky)
        if encoding:
            wrong = (edge != flat).reshape(m, n_az)
            tbr = tb
            begin = wrong.copy()
            begin[:, 1:] &= ~(wrong[:, :-1] & (tbr[:, 1:] == tbr[:, :-1]))
            xp, xb = np.nonzero(begin)
            cont = wrong[:, 1:] & ~begin[:, 1:]  # bins that continue the exception before them
            # each exception's length: up to the next start or the next right bin
            stop = ~np.c_[cont, np.zeros((m, 1), bool)]  # bin k ends an exception (k + 1 does not continue it)
            stop_pt, stop_k = np.nonzero(stop & wrong)
            xl = stop_k - xb + 1  # starts and stops pair up in row-major order
            assert len(stop_pt) == len(xp)
            xe = tbr[xp, xb]
            exc_counts[pts] = np.bincount(xp, minlength=m)
            exc_parts.append((xb, xl, xe))
        else:
            assert st is not None
            x_pt, x_idx = _segments(exc_start[pts], st.exc_counts[pts])
            xb, xl, xe, xp = st.exc_bin[x_idx], st.exc_len[x_idx], st.exc_edge[x_idx], x_pt
        if len(xp):  # the exceptions: their bins on their own edge
            b_of, bins = _segments(xb, xl)
            bp, be_ = xp[b_of], xe[b_of]
            cells = bp * n_az + bins
            winner[cells] = -1
            edge[cells] = be_
        keeps = np.zeros(len(cpt) + 1, bool)
        keeps[winner] = True  # (−1: the extra last flag)
        won = np.flatnonzero(keeps[:-1])  # the candidates that keep a bin, in candidate order
        w_pt, w_e = cpt[won], ce[won]
        if len(xp):  # then the exceptions' edges that are not among them, in exception order
            xk = xp * n_e + xe
            has_x = np.zeros(m, bool)
            has_x[xp] = True
            of_x = has_x[w_pt]  # (only the winners of points with exceptions)
            extra = xk[(xe >= 0) & ~np.isin(xk, w_pt[of_x] * n_e + w_e[of_x])]
            _, fx = np.unique(extra, return_index=True)
            extra = extra[np.sort(fx)]
            w_pt = np.concatenate([w_pt, extra // n_e])
            w_e = np.concatenate([w_e, extra % n_e])
            o2 = np.argsort(w_pt, kind="stable")
            w_pt, w_e = w_pt[o2], w_e[o2]
        state.keep(pts, w_pt, w_e)
        if not encoding:  # (rows come in point order)
            out_runs.append(runs_from_bin_edges(edge.reshape(m, n_az)))
    if not encoding:
        if not out_runs:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
        return tuple(np.concatenate(p) for p in zip(*out_runs, strict=True))
    cat = [np.concatenate(p) if p else np.zeros(0, np.int64) for p in zip(*exc_parts, strict=True)] if exc_parts else [
        np.zeros(0, np.int64)] * 3
    return (EnvelopeStreams(new_counts, np.concatenate(new_parts) if new_parts else np.zeros(0, np.int64),
                            exc_counts, *cat),)


def _import_kernels() -> Any:
    from shadowmatch.core.tiles import _envelope_kernels as k  # ImportError without numba

    return k


def _compiled() -> Any:
    """The compiled kernels module, or None (numba missing, or ``SHADOWMATCH_DECODER=numpy``)."""
    return kernels(_import_kernels)


def _common(eq: F64, px: F64, py: F64, pz: F64, point_index: I64) -> tuple[Any, ...]:
    e = np.ascontiguousarray(eq, dtype=np.float64).reshape(-1, 6)
    return (e if len(e) else np.zeros((1, 6)), np.ascontiguousarray(px, np.float64),
            np.ascontiguousarray(py, np.float64), np.ascontiguousarray(pz, np.float64),
            np.ascontiguousarray(point_index, np.int64))


def encode(eq: F64, px: F64, py: F64, pz: F64, point_index: I64, n_side: int, n_az: int, run_counts: I64,
           run_lengths: I64, run_edges: I64) -> EnvelopeStreams:
    """The streams of a tile's runs (edges ``eq`` in quanta, positions ``px, py, pz`` in quanta of the outdoor
    points ``point_index``, row-major): compiled when numba is installed, else numpy; the same integers."""
    k = _compiled()
    n = len(point_index)
    if k is None:
        bins = np.repeat(run_edges, run_lengths).reshape(n, n_az)
        return _envelope_rows(eq, px, py, pz, point_index, n_side, n_az, bins, None)[0]  # type: ignore[no-any-return]
    s, c = bin_sincos(n_az)
    cap = len(run_edges) + 1  # (a point's new edges are some of its runs' edges)
    x_cap = cap // 8 + 16
    while True:
        ns, ni, xs, xb, xl, xe = (np.zeros(n + 1, np.int64), np.empty(cap, np.int64), np.zeros(n + 1, np.int64),
                                  np.empty(x_cap, np.int64), np.empty(x_cap, np.int64), np.empty(x_cap, np.int64))
        n_new, n_exc = k.encode(*_common(eq, px, py, pz, point_index), n_side, np.r_[s, s], np.r_[c, c],
                                np.ascontiguousarray(run_counts, np.int64),
                                np.ascontiguousarray(run_lengths, np.int64), np.ascontiguousarray(run_edges, np.int64),
                                ns, ni, xs, xb, xl, xe)
        if n_exc >= 0:
            break
        x_cap *= 4
    return EnvelopeStreams(np.diff(ns), ni[:n_new].copy(), np.diff(xs), xb[:n_exc].copy(), xl[:n_exc].copy(),
                           xe[:n_exc].copy())


def decode(eq: F64, px: F64, py: F64, pz: F64, point_index: I64, n_side: int, n_az: int, st: EnvelopeStreams,
           n_runs: int) -> tuple[I64, I64, I64] | None:
    """(run counts, run lengths, run edges) from a tile's streams (the caller checks the ranges of their ids and
    bins first, docs/tile-format.md §9); None if they are not ``n_runs`` runs. Compiled when numba is installed,
    else numpy; the same runs."""
    k = _compiled()
    n = len(point_index)
    if k is None:
        counts, lengths, edges = _envelope_rows(eq, px, py, pz, point_index, n_side, n_az, None, st)
        if len(lengths) != n_runs:
            return None
        return counts, lengths, edges
    s, c = bin_sincos(n_az)
    out_counts = np.empty(n, np.int64)
    args = (*_common(eq, px, py, pz, point_index), n_side, np.r_[s, s], np.r_[c, c], _starts_full(st.new_counts),
            np.ascontiguousarray(st.new_edges, np.int64), _starts_full(st.exc_counts),
            np.ascontiguousarray(st.exc_bin, np.int64), np.ascontiguousarray(st.exc_len, np.int64),
            np.ascontiguousarray(st.exc_edge, np.int64), out_counts)
    cap = min(n_runs, 256 * n + 64)  # (the header's n_runs is not allocated before the runs are there)
    while True:
        out_lengths = np.empty(max(cap, 1), np.int64)
        out_edges = np.empty(max(cap, 1), np.int64)
        got = k.decode(*args, out_lengths, out_edges)  # (counts the runs past the capacity, writes none of them)
        if got != n_runs:
            return None
        if got <= cap:
            return out_counts, out_lengths[:n_runs], out_edges[:n_runs]
        cap = n_runs


def _starts_full(counts: I64) -> I64:
    out = np.zeros(len(counts) + 1, np.int64)
    np.cumsum(counts, out=out[1:])
    return out
