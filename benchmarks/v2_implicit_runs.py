"""A format-v2 candidate measured, not adopted: run ends inferred from the edges' geometry.

Seen from a point, the boundary is the highest edge at each azimuth, so the run of edge ``a`` followed by edge
``b`` ends at the first bin where ``a`` no longer covers the bin centre, or ``b`` covers it and is higher (for open
sky: where ``b`` begins to cover it). A decoder that knows each point's sequence of edges can find that bin itself;
the tile then stores, per run, only the difference between the true length and that prediction (``residuals``),
which is almost always 0. ``python benchmarks/tile_size.py --source … --v2-candidates`` prints what this gives on
a model's tiles: the share of run ends predicted, the bytes of the residuals against v1's lengths, and a compiled
decoder that walks the bins this way (``walk_el_deg``), and one that finds each run's end in closed form
(``closed_el_deg``: endpoint azimuths and the crossing of two lines, a few arctangents per run), against v1's
(core/tiles/fastdecode.py) in the same run.

The prediction must come out the same in every decoder (Python, numba, JavaScript): a float comparison that goes
the other way at a near-tie moves a run end, and then the residuals put the bins of a whole run on the wrong edge.
This script's encoder and decoder share one predicate (``_covers``), and the decoded elevations are checked against
v1's. A real format would also need a margin rule (predictions the encoder may rely on only where no comparison
is within a stated epsilon of a tie) so that decoders whose arithmetic differs by an ulp agree.
"""

from __future__ import annotations

import math
import time

import numpy as np
import zstandard
from numba import njit


@njit(cache=True, inline="always")
def _covers(edges, e, px, py, pz, s, c):  # pragma: no cover - compiled
    """(whether the ray from (px, py) at azimuth (sin s, cos c) meets edge ``e``'s segment ahead, tan el there)."""
    ax = edges[e, 0] - px
    ay = edges[e, 1] - py
    ex = edges[e, 3] - edges[e, 0]
    ey = edges[e, 4] - edges[e, 1]
    uxe = s * ey - c * ex
    if abs(uxe) < 1e-12:
        return False, 0.0
    d = (ax * ey - ay * ex) / uxe
    sp = (ax * c - ay * s) / uxe
    if d <= 1e-9 or sp < 0.0 or sp > 1.0:
        return False, 0.0
    return True, (edges[e, 2] - pz + sp * (edges[e, 5] - edges[e, 2])) / d


@njit(cache=True, inline="always")
def _run_end(edges, a, b, px, py, pz, k, sin_c, cos_c):  # pragma: no cover - compiled
    """The predicted end (exclusive) of the run of edge ``a`` (−1: open sky) starting at bin ``k``, followed by ``b``."""
    n_az = sin_c.shape[0]
    j = k + 1
    while j < n_az:
        cb, tb = (False, 0.0) if b < 0 else _covers(edges, b, px, py, pz, sin_c[j], cos_c[j])
        if a < 0:
            if cb:
                break
        else:
            ca, ta = _covers(edges, a, px, py, pz, sin_c[j], cos_c[j])
            if (not ca) or (cb and tb > ta):
                break
        j += 1
    return j


@njit(cache=True)
def residuals(edges, px, py, pz, counts, lengths, ids, sin_c, cos_c, out):  # pragma: no cover - compiled
    """Per run: its length minus the predicted one (0 for each point's last run, which ends at n_az)."""
    r0 = 0
    for p in range(counts.shape[0]):
        k = 0
        for i in range(counts[p]):
            if i == counts[p] - 1:
                out[r0 + i] = 0
                break
            j = _run_end(edges, ids[r0 + i], ids[r0 + i + 1], px[p], py[p], pz[p], k, sin_c, cos_c)
            out[r0 + i] = lengths[r0 + i] - (j - k)
            k += lengths[r0 + i]
        r0 += counts[p]


from shadowmatch.core.tiles.fastatan import _COEF_RAD  # noqa: E402 (the decoder's arctangent, one place)
from shadowmatch.worker.kernel import _fast_atan2  # noqa: E402 (the kernel's polynomial atan2)
from shadowmatch.worker.runmerge_kernel import coef  # noqa: E402 (the decoder's run coefficients)


@njit(cache=True, inline="always")
def _atan_deg(t):  # pragma: no cover - compiled
    """The decoder's arctangent polynomial (core/tiles/fastdecode.py), degrees, clamped at 0."""
    if t <= 0.0:
        return 0.0
    if t > 1e30:
        return 90.0
    c0, c1, c2, c3, c4, c5, c6, c7 = _COEF_RAD
    u = (t - 1.0) / (t + 1.0)
    z = u * u
    return 45.0 + u * (((((((c7 * z + c6) * z + c5) * z + c4) * z + c3) * z + c2) * z + c1) * z + c0) * 57.29577951308232


@njit(cache=True)
def walk_el_deg(px, py, pz, edges, counts, res, ids, sin_c, cos_c, out):  # pragma: no cover - compiled
    """Elevations from the edge sequence and the residuals: each run's end predicted while its bins are evaluated."""
    n_az = sin_c.shape[0]
    r = 0
    for p in range(px.shape[0]):
        x = px[p]
        y = py[p]
        z0 = pz[p]
        k = 0
        nr = counts[p]
        for i in range(nr):
            a = ids[r + i]
            al = 0.0
            be = 0.0
            if a >= 0:
                al, be, _, _ = coef(edges, a, x, y, z0)
            end = n_az if i == nr - 1 else _run_end(edges, a, ids[r + i + 1], x, y, z0, k, sin_c, cos_c) + res[r + i]
            for j in range(k, min(end, n_az)):
                out[p, j] = _atan_deg(al * sin_c[j] + be * cos_c[j])
            k = end
        r += nr


def last_mask(tb) -> np.ndarray:
    """Per run: False for each point's last run (its end is n_az, nothing to predict)."""
    mask = np.ones(len(tb.run_lengths), dtype=bool)
    last = np.cumsum(tb.run_counts) - 1
    mask[last[tb.run_counts > 0]] = False
    return mask


def measure(tbs, level: int, rate) -> dict[str, float]:
    """The candidate on tiles ``tbs`` (TileBoundaries with unquantised edges; evaluated on the quantised ones, as
    a decoder sees them): run ends predicted, bytes, decode speed against v1's compiled decoder (``rate(fn)``:
    boundaries per second of ``fn``)."""
    from shadowmatch.core.tiles import fastdecode, tileformat
    from shadowmatch.core.tiles.edges import bin_centers_deg
    from shadowmatch.core.tiles.tiling import TileScheme

    th = np.radians(bin_centers_deg(360))
    sin_c, cos_c = np.sin(th), np.cos(th)
    cz = zstandard.ZstdCompressor(level=level)
    prep = []
    ok = ok_c = n_runs = b_len = b_res = b_res_c = b_all = 0
    for tb in tbs:
        _, _, east, north = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
        idx = tb.point_index()
        q = tb.quantum_m
        edges = np.ascontiguousarray(np.rint(tb.edges_m / q) * q)
        pz = np.rint(tb.ground_h_m / q) * q + round(tb.height_above_ground_m / q) * q
        res = np.zeros(len(tb.run_lengths), dtype=np.int64)
        px, py = np.ascontiguousarray(east[idx]), np.ascontiguousarray(north[idx])
        residuals(edges, px, py, pz, tb.run_counts, tb.run_lengths, tb.run_edges, sin_c, cos_c, res)
        res_c = np.zeros(len(tb.run_lengths), dtype=np.int64)
        residuals_closed(edges, px, py, pz, tb.run_counts, tb.run_lengths, tb.run_edges, 360, res_c)
        ok_c += int((res_c[last_mask(tb)] == 0).sum())
        b_res_c += len(cz.compress(tileformat._planes(tileformat._zigzag(res_c), 2)))
        mask = last_mask(tb)
        ok += int((res[mask] == 0).sum())
        n_runs += int(mask.sum())
        b_len += len(cz.compress(tileformat._planes(tb.run_lengths.astype(np.uint64), 2)))
        b_res += len(cz.compress(tileformat._planes(tileformat._zigzag(res), 2)))
        b_all += len(tileformat.encode_tile(tb, level=level))
        prep.append((px, py, pz, edges, tb.run_counts, tb.run_lengths, tb.run_edges, res, res_c))
    n_out = sum(len(p[0]) for p in prep)
    diff = 0.0
    diff_c = 0.0
    for px, py, pz, edges, c, ln, ids, res, res_c in prep:
        v1 = fastdecode.el_deg(px, py, pz, edges, c, ln, ids, sin_c, cos_c)
        out = np.empty((len(px), 360), dtype=np.float32)
        walk_el_deg(px, py, pz, edges, c, res, ids, sin_c, cos_c, out)
        out_c = np.empty((len(px), 360), dtype=np.float32)
        closed_el_deg(px, py, pz, edges, c, res_c, ids, sin_c, cos_c, out_c)
        if v1 is not None:
            diff = max(diff, float(np.abs(v1 - out).max()))
            diff_c = max(diff_c, float(np.abs(v1 - out_c).max()))

    def dec_v1() -> None:
        for px, py, pz, edges, c, ln, ids, _, _ in prep:
            fastdecode.el_deg(px, py, pz, edges, c, ln, ids, sin_c, cos_c)

    def dec_walk() -> None:
        for px, py, pz, edges, c, _, ids, res, _ in prep:
            walk_el_deg(px, py, pz, edges, c, res, ids, sin_c, cos_c, np.empty((len(px), 360), dtype=np.float32))

    def dec_closed() -> None:
        for px, py, pz, edges, c, _, ids, _, res_c in prep:
            closed_el_deg(px, py, pz, edges, c, res_c, ids, sin_c, cos_c, np.empty((len(px), 360), dtype=np.float32))

    def dec_closed_v1() -> None:  # the lengths from the closed form, then v1's compiled evaluation
        for px, py, pz, edges, c, _, ids, _, res_c in prep:
            ln = np.empty(len(ids), dtype=np.int64)
            closed_lengths(px, py, pz, edges, c, res_c, ids, 360, ln)
            fastdecode.el_deg(px, py, pz, edges, c, ln, ids, sin_c, cos_c)

    for px, py, pz, edges, c, ln, ids, _, res_c in prep:  # the first step gives back v1's lengths exactly
        got = np.empty(len(ids), dtype=np.int64)
        closed_lengths(px, py, pz, edges, c, res_c, ids, 360, got)
        assert np.array_equal(got, ln), "closed-form lengths differ from the tile's"

    t0 = time.process_time()
    speeds = {"v1": rate(dec_v1), "walk": rate(dec_walk), "closed": rate(dec_closed),
              "closed_v1": rate(dec_closed_v1)}
    return {"predicted": ok / max(1, n_runs), "lengths_B": b_len / n_out, "residuals_B": b_res / n_out,
            "v1_B": b_all / n_out, "v2_B": (b_all - b_len + b_res) / n_out, "max_el_diff_deg": diff,
            "v1_per_s": speeds["v1"], "walk_per_s": speeds["walk"], "cpu_s": time.process_time() - t0,
            "predicted_closed": ok_c / max(1, n_runs), "v2_closed_B": (b_all - b_len + b_res_c) / n_out,
            "closed_per_s": speeds["closed"], "max_el_diff_closed_deg": diff_c,
            "closed_v1_per_s": speeds["closed_v1"]}


# --- the same prediction in closed form: a few arctangents per run instead of a walk over its bins -------------

@njit(cache=True, inline="always")
def _rel(phi, th0):  # pragma: no cover - compiled
    """phi − th0 wrapped to [−π, π)."""
    d = phi - th0
    while d >= math.pi:
        d -= 2.0 * math.pi
    while d < -math.pi:
        d += 2.0 * math.pi
    return d


@njit(cache=True, inline="always")
def _azimuths(edges, e, px, py):  # pragma: no cover - compiled
    """The azimuths [rad] of edge ``e``'s two endpoints from (px, py) (0, 0 for open sky)."""
    if e < 0:
        return 0.0, 0.0
    return _fast_atan2(edges[e, 0] - px, edges[e, 1] - py), _fast_atan2(edges[e, 3] - px, edges[e, 4] - py)


@njit(cache=True, inline="always")
def _run_end_closed(a, b, pa0, pa1, pb0, pb1, aa, ab, ba, bb, k, step, n_az):  # pragma: no cover - compiled
    """The predicted end of the run of ``a`` from bin ``k``, followed by ``b`` (endpoint azimuths ``pa*``, ``pb*``;
    line coefficients ``aa, ab`` and ``ba, bb``): the first bin past ``a``'s far endpoint, or the first bin inside
    ``b``'s span where ``b``'s line is above ``a``'s, whichever comes first."""
    th0 = (k + 0.5) * step
    end = n_az
    if a >= 0:
        end = min(n_az, k + math.floor(max(_rel(pa0, th0), _rel(pa1, th0)) / step) + 1)
    if b < 0:
        return max(end, k + 1)
    la = _rel(pb0, th0)
    lb = _rel(pb1, th0)
    j_lo = max(k + 1, k + math.ceil(min(la, lb) / step))
    j_hi = k + math.floor(max(la, lb) / step)
    if j_lo > j_hi or j_lo >= end:
        return max(end, k + 1)
    if a < 0:
        return j_lo
    dal = ba - aa
    dbe = bb - ab
    t1 = (j_lo + 0.5) * step
    if dal * math.sin(t1) + dbe * math.cos(t1) > 0.0:
        return j_lo
    # f(θ) = Δα sin θ + Δβ cos θ = R sin(θ + ψ) rises through 0 at θ = −ψ (mod 2π)
    up = -_fast_atan2(dbe, dal) - t1
    while up < 0.0:
        up += 2.0 * math.pi
    while up >= 2.0 * math.pi:
        up -= 2.0 * math.pi
    j = j_lo + math.floor(up / step) + 1
    if j <= j_hi and j < end:
        return j
    return end


@njit(cache=True, inline="always")
def _ab(edges, e, px, py, pz):  # pragma: no cover - compiled
    if e < 0:
        return 0.0, 0.0
    a, b, _, _ = coef(edges, e, px, py, pz)
    return a, b


@njit(cache=True)
def residuals_closed(edges, px, py, pz, counts, lengths, ids, n_az, out):  # pragma: no cover - compiled
    """As :func:`residuals`, with the closed-form prediction (each edge's azimuths and line computed once per run)."""
    step = 2.0 * math.pi / n_az
    r0 = 0
    for p in range(counts.shape[0]):
        x = px[p]
        y = py[p]
        z = pz[p]
        k = 0
        a = ids[r0]
        pa0, pa1 = _azimuths(edges, a, x, y)
        aa, ab = _ab(edges, a, x, y, z)
        for i in range(counts[p]):
            if i == counts[p] - 1:
                out[r0 + i] = 0
                break
            b = ids[r0 + i + 1]
            pb0, pb1 = _azimuths(edges, b, x, y)
            ba, bb = _ab(edges, b, x, y, z)
            j = _run_end_closed(a, b, pa0, pa1, pb0, pb1, aa, ab, ba, bb, k, step, n_az)
            out[r0 + i] = lengths[r0 + i] - (j - k)
            k += lengths[r0 + i]
            a, pa0, pa1, aa, ab = b, pb0, pb1, ba, bb
        r0 += counts[p]


@njit(cache=True)
def closed_el_deg(px, py, pz, edges, counts, res, ids, sin_c, cos_c, out):  # pragma: no cover - compiled
    """Elevations from the edge sequence and the closed-form residuals: the lengths (:func:`closed_lengths`), then
    one loop over the runs and their bins with this module's arctangent (no vector lanes)."""
    n_az = sin_c.shape[0]
    lengths = np.empty(ids.shape[0], dtype=np.int64)
    closed_lengths(px, py, pz, edges, counts, res, ids, n_az, lengths)
    r = 0
    for p in range(px.shape[0]):
        k = 0
        for _ in range(counts[p]):
            aa, ab = _ab(edges, ids[r], px[p], py[p], pz[p])
            end = min(k + lengths[r], n_az)
            for j in range(k, end):
                out[p, j] = _atan_deg(aa * sin_c[j] + ab * cos_c[j])
            k = end
            r += 1


@njit(cache=True)
def closed_lengths(px, py, pz, edges, counts, res, ids, n_az, out):  # pragma: no cover - compiled
    """The run lengths that the edge sequence and the closed-form residuals give (the inverse of
    :func:`residuals_closed`): a v2 decoder's first step, after which v1's compiled evaluation
    (core/tiles/fastdecode.py) runs unchanged."""
    step = 2.0 * math.pi / n_az
    r = 0
    for p in range(px.shape[0]):
        x = px[p]
        y = py[p]
        z0 = pz[p]
        k = 0
        nr = counts[p]
        a = ids[r]
        pa0, pa1 = _azimuths(edges, a, x, y)
        aa, ab = _ab(edges, a, x, y, z0)
        for i in range(nr):
            if i == nr - 1:
                end = n_az
            else:
                b = ids[r + i + 1]
                pb0, pb1 = _azimuths(edges, b, x, y)
                ba, bb = _ab(edges, b, x, y, z0)
                end = _run_end_closed(a, b, pa0, pa1, pb0, pb1, aa, ab, ba, bb, k, step, n_az) + res[r + i]
            out[r + i] = end - k
            k = end
            if i < nr - 1:
                a, pa0, pa1, aa, ab = b, pb0, pb1, ba, bb
        r += nr
