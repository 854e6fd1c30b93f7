"""Boundaries from building edges: the geometry that the tile format stores and the decoder evaluates.

A building boundary is made of runs of azimuth bins in which one building edge (a 3D segment: a wall's
top edge, or a roof or mesh edge) is the highest thing seen. Given the point, the winning edge and the
bin's azimuth, the elevation and the horizontal distance follow exactly:

For a point P, an edge from A to B (horizontal vectors ``a = A − P``, ``e = B − A``, heights
``hA = zA − zP``, ``dz = zB − zA``) and the unit ray ``u = (sin θ, cos θ)`` (θ clockwise from north),
the ray meets the edge's vertical plane at horizontal distance ``d = (a × e) / (u × e)``, at the height
``h = hA + s·dz`` with ``s = (a × u) / (u × e)``. Both tan(el) = h / d and 1 / d are linear in
(sin θ, cos θ)::

    tan el = α sin θ + β cos θ,   α = (hA·ey − dz·ay) / (a × e),   β = (dz·ax − hA·ex) / (a × e)
    1 / d  = γ sin θ + δ cos θ,   γ = ey / (a × e),                δ = −ex / (a × e)

so a whole run costs four coefficients, and a bin two multiply-adds and one arctan.

**What a bin holds**: bin ``k`` of ``n_az`` covers azimuths [k·360/n_az, (k+1)·360/n_az) and holds the
elevation and distance of the highest edge **at the bin's centre azimuth** (k + ½)·360/n_az, not the
maximum over the bin. Open sky is elevation 0 and distance +inf; elevations below the horizon are 0.
"""

from __future__ import annotations

import numpy as np

from shadowmatch.core.arrays import F64, I64

__all__ = [
    "OPEN_SKY",
    "bin_centers_deg",
    "brute_force_bin_edges",
    "run_coefficients",
    "run_dist_coefficients",
    "run_el_coefficients",
    "runs_from_bin_edges",
    "runs_values",
]

OPEN_SKY = -1
"""Edge index of a bin in which no building edge is seen."""



def bin_centers_deg(n_az: int) -> F64:
    """Centre azimuths [deg] of the ``n_az`` bins: (k + ½)·360/n_az."""
    return (np.arange(n_az, dtype=np.float64) + 0.5) * (360.0 / n_az)


def _edge_table(edges_m: F64, rows: str) -> F64:
    """Per-edge constants for the per-run coefficients, one row each of ``rows`` (letters below), plus a
    last column for open sky whose cross product is +inf (so its coefficients come out 0).

    With A = (x1, y1, z1), e = (ex, ey, dz) = B − A, the cross product of the run's point P is
    ``a × e = C − px·ey + py·ex`` with ``C = x1·ey − y1·ex`` (c), and the numerators of α and β are
    ``(z1·ey − dz·y1) − pz·ey + dz·py`` (α: row ``a``) and ``(dz·x1 − z1·ex) − dz·px + pz·ex`` (``b``): the
    terms that depend on the edge alone are computed once per edge, not once per run.
    """
    e = np.asarray(edges_m, dtype=np.float64)
    ex = e[:, 3] - e[:, 0]
    ey = e[:, 4] - e[:, 1]
    dz = e[:, 5] - e[:, 2]
    x1, y1, z1 = e[:, 0], e[:, 1], e[:, 2]
    cols = {"x": ex, "y": ey, "z": dz, "c": x1 * ey - y1 * ex, "a": z1 * ey - dz * y1, "b": dz * x1 - z1 * ex}
    tab = np.zeros((len(rows), len(e) + 1))
    for i, r in enumerate(rows):
        tab[i, :-1] = cols[r]
    tab[rows.index("c"), -1] = np.inf
    return tab


def _per_run(edges_m: F64, edge_idx: I64, rows: str) -> F64:
    """The :func:`_edge_table` rows ``rows`` of each run's edge (open-sky runs take the open-sky column):
    (len(rows), n_runs), one gather."""
    k = np.where(edge_idx < 0, len(edges_m), edge_idx)
    out: F64 = np.take(_edge_table(edges_m, rows), k, axis=1)
    return out


def _inverse_cross(c: F64, ey: F64, ex: F64, px_m: F64, py_m: F64) -> F64:
    """1 / (a × e) per run (0 for open sky and for edges seen edge-on, |a × e| < 1e-12); overwrites ``c``."""
    cross = c
    cross -= px_m * ey
    cross += py_m * ex
    cross[np.abs(cross) < 1e-12] = np.inf
    return np.divide(1.0, cross, out=cross)


def run_el_coefficients(px_m: F64, py_m: F64, pz_m: F64, edges_m: F64, edge_idx: I64) -> tuple[F64, F64]:
    """(α, β) of each run, tan el = α sin θ + β cos θ (see the module docstring); zeros for open sky and
    edge-on edges. Arguments as for :func:`run_coefficients`."""
    if len(edges_m) == 0 or len(edge_idx) == 0:
        return np.zeros(len(edge_idx)), np.zeros(len(edge_idx))
    ey, ex, c, a, dz, b = _per_run(edges_m, edge_idx, "yxcazb")
    inv = _inverse_cross(c, ey, ex, px_m, py_m)
    alpha = a
    alpha -= pz_m * ey
    alpha += dz * py_m
    alpha *= inv
    beta = b
    beta -= dz * px_m
    beta += pz_m * ex
    beta *= inv
    return alpha, beta


def run_dist_coefficients(px_m: F64, py_m: F64, edges_m: F64, edge_idx: I64) -> tuple[F64, F64]:
    """(γ, δ) of each run, 1 / d = γ sin θ + δ cos θ (see the module docstring); zeros for open sky and
    edge-on edges. Arguments as for :func:`run_coefficients` (heights do not matter here)."""
    if len(edges_m) == 0 or len(edge_idx) == 0:
        return np.zeros(len(edge_idx)), np.zeros(len(edge_idx))
    ey, ex, c = _per_run(edges_m, edge_idx, "yxc")
    inv = _inverse_cross(c, ey, ex, px_m, py_m)
    gamma = ey * inv
    delta = ex * inv
    np.negative(delta, out=delta)
    return gamma, delta


def run_coefficients(
    px_m: F64, py_m: F64, pz_m: F64, edges_m: F64, edge_idx: I64
) -> tuple[F64, F64, F64, F64]:
    """(α, β, γ, δ) of each run (see the module docstring); zeros for open sky and edge-on edges.

    ``px_m, py_m, pz_m``: (n_runs,) position of each run's point in the tile frame [m];
    ``edges_m``: (n_edges, 6) x1, y1, z1, x2, y2, z2 [m]; ``edge_idx``: (n_runs,) index into
    ``edges_m`` or :data:`OPEN_SKY`. (The decoder evaluates the two pairs separately and the distance
    pair only when asked: :func:`run_el_coefficients`, :func:`run_dist_coefficients`.)
    """
    alpha, beta = run_el_coefficients(px_m, py_m, pz_m, edges_m, edge_idx)
    gamma, delta = run_dist_coefficients(px_m, py_m, edges_m, edge_idx)
    return alpha, beta, gamma, delta


def runs_values(px_m: F64, py_m: F64, pz_m: F64, edges_m: F64, run_counts: I64, run_lengths: I64,
                run_edges: I64, n_az: int) -> tuple[F64, F64]:
    """The boundary that runs describe, in float64 without quantisation (the reference a decoded tile is checked
    against): elevation [deg] and distance [m] (∞ for open sky), (n_points, n_az), each run's edge evaluated as
    its line at the bin centres. ``px_m, py_m, pz_m``: (n_points,) the points in the tile frame [m]."""
    rep = np.repeat
    a, b, g, d = run_coefficients(rep(px_m, run_counts), rep(py_m, run_counts), rep(pz_m, run_counts), edges_m,
                                  run_edges)
    th = np.radians(bin_centers_deg(n_az))
    shape = (len(px_m), n_az)
    s, c = np.sin(th), np.cos(th)
    t = rep(a, run_lengths).reshape(shape) * s + rep(b, run_lengths).reshape(shape) * c
    inv = rep(g, run_lengths).reshape(shape) * s + rep(d, run_lengths).reshape(shape) * c
    with np.errstate(divide="ignore"):
        dist = np.where(inv > 0, 1.0 / inv, np.inf)
    return np.degrees(np.arctan(np.maximum(t, 0.0))), dist


def runs_from_bin_edges(bin_edge: I64) -> tuple[I64, I64, I64]:
    """Run-length code of a winning-edge array.

    ``bin_edge``: (n_points, n_az) edge index per point and bin (:data:`OPEN_SKY` for none).
    Returns ``run_counts`` (n_points,), ``run_lengths`` (n_runs,) and ``run_edges`` (n_runs,), runs in
    point order, each point's runs starting at bin 0.
    """
    b = np.asarray(bin_edge, dtype=np.int64)
    n_points, n_az = b.shape
    starts = np.ones_like(b, dtype=bool)
    starts[:, 1:] = b[:, 1:] != b[:, :-1]
    flat = starts.ravel()
    pos = np.flatnonzero(flat)
    run_counts = starts.sum(axis=1).astype(np.int64)
    ends = np.append(pos[1:], n_points * n_az)
    run_lengths = (ends - pos).astype(np.int64)
    run_edges = b.ravel()[pos]
    return run_counts, run_lengths, run_edges


def brute_force_bin_edges(
    px_m: F64, py_m: F64, pz_m: F64, edges_m: F64, n_az: int, *, chunk: int = 64
) -> tuple[I64, F64, F64]:
    """Reference kernel: for each point and bin centre, the highest edge by testing every edge.

    Slow (points × bins × edges) and exact; the worker's kernels are checked against it.
    Returns ``bin_edge`` (n_points, n_az) int64, ``el_deg`` and ``dist_m`` (n_points, n_az).
    """
    th = np.radians(bin_centers_deg(n_az))
    ux, uy = np.sin(th), np.cos(th)
    n = len(px_m)
    out_e = np.full((n, n_az), OPEN_SKY, dtype=np.int64)
    out_t = np.zeros((n, n_az))
    out_d = np.full((n, n_az), np.inf)
    if len(edges_m) == 0:
        return out_e, out_t, out_d
    e = np.asarray(edges_m, dtype=np.float64)
    ex = (e[:, 3] - e[:, 0])[None, None, :]
    ey = (e[:, 4] - e[:, 1])[None, None, :]
    uxe = ux[None, :, None] * ey - uy[None, :, None] * ex  # u × e: (1, n_az, n_edges)
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(n, s0 + chunk))
        ax = e[None, :, 0] - px_m[sl, None]
        ay = e[None, :, 1] - py_m[sl, None]
        ha = e[None, :, 2] - pz_m[sl, None]
        dz = (e[:, 5] - e[:, 2])[None, :]
        axe = (ax * ey[0] - ay * ex[0])[:, None, :]
        axu = ax[:, None, :] * uy[None, :, None] - ay[:, None, :] * ux[None, :, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            d = axe / uxe
            s = axu / uxe
            h = ha[:, None, :] + s * dz[:, None, :]
            t = h / d
        # A and B on opposite sides of the ray, each side from the endpoint itself (zero: the positive side), so
        # that edges sharing a vertex agree on it and a ray through the vertex meets exactly one of two edges on
        # opposite sides (watertight; s tested against 0 and 1 rounds differently for the two)
        bx = e[None, :, 3] - px_m[sl, None]
        by = e[None, :, 4] - py_m[sl, None]
        bxu = bx[:, None, :] * uy[None, :, None] - by[:, None, :] * ux[None, :, None]
        ok = (np.abs(uxe) > 1e-12) & (d > 1e-9) & ((axu >= 0.0) != (bxu >= 0.0)) & (h > 0.0)
        t = np.where(ok, t, -np.inf)
        best = np.argmax(t, axis=2)
        bt = np.take_along_axis(t, best[:, :, None], axis=2)[:, :, 0]
        bd = np.take_along_axis(np.broadcast_to(d, t.shape), best[:, :, None], axis=2)[:, :, 0]
        hit = np.isfinite(bt)
        out_e[sl] = np.where(hit, best, OPEN_SKY)
        out_t[sl] = np.where(hit, np.degrees(np.arctan(np.where(hit, bt, 0.0))), 0.0)
        out_d[sl] = np.where(hit, bd, np.inf)
    return out_e, out_t, out_d
