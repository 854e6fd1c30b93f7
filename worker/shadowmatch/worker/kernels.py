"""Skymask kernels: for each candidate point and azimuth bin, the building edge seen highest.

**What a bin holds** (the same definition as :mod:`shadowmatch.core.edges`): bin ``k`` of ``n_az``
holds the elevation [deg] and horizontal distance [m] of the highest building point **on the ray at
the bin's centre azimuth** (k + ½)·360/n_az (clockwise from true north), together with the index of
the building edge that point lies on. Not the maximum over the bin. Open sky (nothing above the
point's horizontal plane) is elevation 0, distance +inf, edge −1.

**Why edges are enough.** Along the vertical half-plane through a point P at azimuth θ, the
intersection with a planar face is a segment, and tan(el) = h / d along it is a linear-fractional
function of the position on the segment, hence monotonic: its maximum is at an end, which lies on a
face edge. So the highest point on a ray is on some edge, and the kernels only project edges:

- *prisms* (LoD1 extruded footprints): the wall top edges; the roof is flat, so its interior edges
  never win;
- *meshes* (LoD2 roofs, OBJ/PLY/glTF): the deduplicated triangle edges.

**Silhouette cull (exact).** An edge can hold the maximum only if its two adjacent faces lie on the same
side of the plane through P and the edge (otherwise elevation keeps rising across it). With the
third vertices C1, C2 of the two faces, the side of Ci is ``Ni·(A − P)`` with
``Ni = (B − A) × (Ci − A)`` (a signed tetrahedron volume, independent of face winding), so the test
is two dot products per point and edge. Coplanar neighbours (triangulation diagonals) always fail it;
boundary and non-manifold edges are always kept. For a prism wall top edge C1 is below the edge
(the wall) and C2 on the roof: only walls facing the point pass, as it should be.

**Culling with a two-level uniform grid (exact).** Edges are binned into square cells (``cell_m``,
default 64 m) by midpoint, cells into blocks of ``block_cells``² cells; each cell and block has a
bounding circle and a maximum height. Blocks, and cells within a block, are visited in order of
distance from the tile centre (near first, so the boundary rises early). A block or cell is skipped
when its upper bound ``(z_max − z_P)/(D − r)`` does not exceed the current boundary anywhere in its
angular span ``φ ± asin(r/D)`` (spans under 32 bins are checked bin by bin, wider ones against
per-sector minima of the boundary, 8 bins per sector); an edge is skipped the same way with its own
bound (highest end over nearest distance); the visit stops when no remaining block can beat the
lowest current bin. Every test is conservative, and every bound carries a relative slack
(``BOUND_SLACK``) against rounding, so the culls only skip edges that cannot strictly beat the
boundary: culling on and off give bit-identical winners (the visiting order is the same either way). Edge azimuths
use a fast atan2 (error < 2.1e-4 rad) with a 5e-4 rad margin, and the first and last bin of each
span are then trimmed with the exact ray–segment test of the reference, so the bins an edge covers
are exactly those whose centre ray meets it.

**Frames.** Kernels take points and edges in one frame, the tile frame (ENU about the tile centre at
height 0); :mod:`shadowmatch.worker.grid` maps model edges there exactly through ECEF.

A brute-force **ray-cast reference** (:func:`raycast_reference`) checks both kernels: for each bin
centre it scans down for the highest elevation whose ray still hits the model's triangles and
refines it by bisection (Embree via trimesh when ``embreex`` is installed, else a pure-numpy
Möller–Trumbore fallback).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.edges import OPEN_SKY, bin_centers_deg
from shadowmatch.core.errors import InputError, ModelError

__all__ = [
    "EdgeSet",
    "SkymaskResult",
    "mesh_edges",
    "model_edges",
    "model_triangles",
    "prism_edges",
    "raycast_reference",
    "skymask",
]

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

try:  # numba is a worker dependency; the pure-python fallback keeps the module importable without it
    from numba import njit
except ImportError:  # pragma: no cover - exercised only without numba
    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(f):  # type: ignore[no-untyped-def]
            return f
        return wrap(args[0]) if args and callable(args[0]) else wrap


# --------------------------------------------------------------------------------------------------
# Edge sets
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class EdgeSet:
    """Candidate edges with their silhouette-test normals, all in one frame [m].

    ``edges_m`` (E, 6) float64 x1, y1, z1, x2, y2, z2; ``n1``, ``n2`` (E, 3) float64 the normals
    ``(B − A) × (Ci − A)`` of the two adjacent faces (see the module docstring); ``always`` (E,) bool:
    keep the edge without the silhouette test (boundary or non-manifold mesh edges).
    """

    edges_m: F64
    n1: F64
    n2: F64
    always: NDArray[np.bool_]

    def __len__(self) -> int:
        return len(self.edges_m)

    @classmethod
    def empty(cls) -> EdgeSet:
        return cls(np.zeros((0, 6)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=bool))

    @classmethod
    def concat(cls, parts: list[EdgeSet]) -> EdgeSet:
        parts = [p for p in parts if len(p)]
        if not parts:
            return cls.empty()
        return cls(
            np.concatenate([p.edges_m for p in parts]),
            np.concatenate([p.n1 for p in parts]),
            np.concatenate([p.n2 for p in parts]),
            np.concatenate([p.always for p in parts]),
        )

    def transformed(self, affine: F64) -> EdgeSet:
        """This edge set mapped by a (3, 4) affine matrix [R | t] (normals rotate with R)."""
        r = affine[:, :3]
        t = affine[:, 3]
        a = self.edges_m[:, :3] @ r.T + t
        b = self.edges_m[:, 3:] @ r.T + t
        return EdgeSet(np.hstack([a, b]), self.n1 @ r.T, self.n2 @ r.T, self.always)

    def subset(self, mask: NDArray[np.bool_] | I64) -> EdgeSet:
        return EdgeSet(self.edges_m[mask], self.n1[mask], self.n2[mask], self.always[mask])


def _ring_edges(coords: F64, roof_h_m: float, solid_left: bool) -> EdgeSet:
    """Wall top edges of one closed ring at height ``roof_h_m``; the solid lies left of A→B if
    ``solid_left`` (exterior CCW, interiors CW)."""
    xy = np.asarray(coords, dtype=np.float64)[:, :2]
    if len(xy) >= 2 and np.allclose(xy[0], xy[-1]):
        xy = xy[:-1]
    if len(xy) < 3:
        return EdgeSet.empty()
    a = xy
    b = np.roll(xy, -1, axis=0)
    ex = b[:, 0] - a[:, 0]
    ey = b[:, 1] - a[:, 1]
    length = np.hypot(ex, ey)
    keep = length > 1e-6
    a, b, ex, ey, length = a[keep], b[keep], ex[keep], ey[keep], length[keep]
    n = len(a)
    z = np.full(n, roof_h_m)
    edges = np.column_stack([a[:, 0], a[:, 1], z, b[:, 0], b[:, 1], z])
    e3 = np.column_stack([ex, ey, np.zeros(n)])
    down = np.tile([0.0, 0.0, -1.0], (n, 1))
    sgn = 1.0 if solid_left else -1.0
    left = np.column_stack([-ey, ex, np.zeros(n)]) / length[:, None] * sgn  # towards the roof
    return EdgeSet(edges, np.cross(e3, down), np.cross(e3, left), np.zeros(n, dtype=bool))


def prism_edges(footprint: object, roof_h_m: float) -> EdgeSet:
    """The wall top edges of an extruded footprint (shapely Polygon/MultiPolygon) at ``roof_h_m`` [m]."""
    import shapely
    from shapely.geometry.polygon import orient

    geoms = getattr(footprint, "geoms", [footprint])
    parts = []
    for poly in geoms:
        if poly is None or poly.is_empty or not isinstance(poly, shapely.Polygon):
            continue
        p = orient(poly, sign=1.0)  # exterior CCW, interiors CW: the solid is on the left of every edge
        parts.append(_ring_edges(np.asarray(p.exterior.coords), roof_h_m, True))
        for ring in p.interiors:
            parts.append(_ring_edges(np.asarray(ring.coords), roof_h_m, True))
    return EdgeSet.concat(parts)


def mesh_edges(vertices_m: F64, faces: I64) -> EdgeSet:
    """The deduplicated triangle edges of a mesh with their silhouette normals.

    ``vertices_m`` (n, 3) float64 [m], ``faces`` (m, 3) int. Vertical edges (no horizontal extent)
    are dropped: they subtend no azimuth. Vertices within about 1 mm are welded first. Edges shared by
    exactly two faces get the silhouette test;
    boundary and non-manifold edges are always kept. Degenerate (zero-area) faces are ignored.
    """
    v = np.asarray(vertices_m, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) == 0:
        return EdgeSet.empty()
    if f.min() < 0 or f.max() >= len(v):
        raise ModelError(f"mesh faces index vertices outside [0, {len(v) - 1}]")
    # Weld vertices closer than ~1 mm (surfaces often repeat their corners) so shared edges are found.
    _, first_of, inv = np.unique(np.round(v / 1e-3).astype(np.int64), axis=0, return_index=True, return_inverse=True)
    v = v[first_of]
    f = inv.reshape(-1)[f]
    area2 = np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    f = f[area2 > 1e-9]
    if len(f) == 0:
        return EdgeSet.empty()
    # Half-edges: (i, j) with opposite vertex k, for the three sides of each face.
    hi = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    hj = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    hk = np.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    lo = np.minimum(hi, hj)
    up = np.maximum(hi, hj)
    key = lo * np.int64(len(v)) + up
    order = np.argsort(key, kind="stable")
    key_s = key[order]
    starts = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    counts = np.diff(np.r_[starts, len(key_s)])
    first = order[starts]
    a_i = lo[first]
    b_i = up[first]
    c1 = hk[first]
    second = order[np.minimum(starts + 1, len(order) - 1)]
    c2 = np.where(counts >= 2, hk[second], c1)
    A = v[a_i]
    B = v[b_i]
    horiz = np.hypot(B[:, 0] - A[:, 0], B[:, 1] - A[:, 1]) > 1e-6
    e3 = B - A
    n1 = np.cross(e3, v[c1] - A)
    n2 = np.cross(e3, v[c2] - A)
    always = counts != 2
    edges = np.hstack([A, B])
    return EdgeSet(edges, n1, n2, always).subset(horiz)


def model_edges(model: object) -> EdgeSet:
    """Every candidate edge of a :class:`~shadowmatch.worker.model.CityModel` in its local frame."""
    parts = []
    for b in model.buildings:  # type: ignore[attr-defined]
        if b.mesh_vertices_m is not None and b.mesh_faces is not None:
            parts.append(mesh_edges(b.mesh_vertices_m, b.mesh_faces))
        elif b.roof_h_m is not None:
            parts.append(prism_edges(b.footprint, float(b.roof_h_m)))
    return EdgeSet.concat(parts)


def model_triangles(model: object) -> tuple[F64, I64]:
    """All of a model's surfaces as one triangle soup (vertices (n, 3) [m], faces (m, 3)), for ray
    casting. Prisms become walls (base to roof) plus a roof triangulated with earcut."""
    import shapely
    import trimesh
    from shapely.geometry.polygon import orient

    verts: list[F64] = []
    faces: list[I64] = []
    n0 = 0
    for b in model.buildings:  # type: ignore[attr-defined]
        if b.mesh_vertices_m is not None and b.mesh_faces is not None:
            verts.append(np.asarray(b.mesh_vertices_m, dtype=np.float64))
            faces.append(np.asarray(b.mesh_faces, dtype=np.int64) + n0)
            n0 += len(b.mesh_vertices_m)
            continue
        if b.roof_h_m is None:
            continue
        for poly in getattr(b.footprint, "geoms", [b.footprint]):
            if not isinstance(poly, shapely.Polygon) or poly.is_empty:
                continue
            poly = orient(poly, 1.0)
            z0, z1 = float(b.base_h_m), float(b.roof_h_m)
            for ring in [poly.exterior, *poly.interiors]:
                xy = np.asarray(ring.coords)[:-1, :2]
                m = len(xy)
                if m < 2:
                    continue
                v = np.vstack([np.column_stack([xy, np.full(m, z0)]), np.column_stack([xy, np.full(m, z1)])])
                i = np.arange(m)
                j = (i + 1) % m
                fq = np.vstack([np.column_stack([i, j, j + m]), np.column_stack([i, j + m, i + m])])
                verts.append(v)
                faces.append(fq + n0)
                n0 += len(v)
            try:
                rv, rf = trimesh.creation.triangulate_polygon(poly, engine="earcut")
            except Exception:  # a roof earcut cannot triangulate: the walls still block the rays
                continue
            verts.append(np.column_stack([rv, np.full(len(rv), float(b.roof_h_m))]))
            faces.append(np.asarray(rf, dtype=np.int64) + n0)
            n0 += len(rv)
    if not verts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    return np.vstack(verts), np.vstack(faces).astype(np.int64)


# --------------------------------------------------------------------------------------------------
# The edge-projection engine (numba)
# --------------------------------------------------------------------------------------------------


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


@njit(cache=True)
def _project_points(  # pragma: no cover - compiled
    px, py, pz, E, N1, N2, always,
    cell_start, cell_cx, cell_cy, cell_r, cell_zmax,
    blk_start, blk_cx, blk_cy, blk_r, blk_zmax, blk_dc,
    n_az, sin_c, cos_c, out_idx, out_el, out_dist, use_cull, want_values, stats,
):
    step = 2.0 * math.pi / n_az
    # Fast azimuths (error <= FAST_ATAN2_ERR) with exact trimming, unless bins are too fine for it.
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
        for k in range(n_az):
            best[k] = 0.0
            idx[k] = -1
        for q in range(n_sec):
            sec_min[q] = 0.0
            dirty[q] = False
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
                        continue
                    if not always[e]:
                        s1 = N1[e, 0] * ax + N1[e, 1] * ay + N1[e, 2] * ha
                        s2 = N2[e, 0] * ax + N2[e, 1] * ay + N2[e, 2] * ha
                        if s1 * s2 < 0.0:
                            continue
                    ex = bx - ax
                    ey = by - ay
                    dz = hb - ha
                    cross = ax * ey - ay * ex
                    if abs(cross) <= 1e-12 * (ex * ex + ey * ey):
                        continue  # the edge's line passes through the point: seen edge-on
                    stats[3] += 1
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
                    k0 = math.ceil((lo - eps) / step - 0.5)
                    k1 = math.floor((lo + span + eps) / step - 0.5)
                    if fast:
                        # The approximate angles widened the range by eps: trim each end exactly
                        # (the ray at the bin centre must meet the segment: d > 0 and 0 <= s <= 1).
                        if k1 >= k0 and not _ray_meets(k0, n_az, sin_c, cos_c, ax, ay, ex, ey, cross):
                            k0 += 1
                        if k1 >= k0 and not _ray_meets(k1, n_az, sin_c, cos_c, ax, ay, ex, ey, cross):
                            k1 -= 1
                    if k1 < k0:
                        continue
                    if use_cull and k1 - k0 >= SECTOR:
                        # Upper bound of the edge's tan(el): its highest end over its nearest distance.
                        ee = ex * ex + ey * ey
                        tt = min(1.0, max(0.0, -(ax * ex + ay * ey) / ee))
                        qx = ax + tt * ex
                        qy = ay + tt * ey
                        dmin = math.sqrt(qx * qx + qy * qy)
                        if dmin > 1e-9 and not _span_may_beat(k0, k1, max(ha, hb) / dmin * BOUND_SLACK, best, sec_min, dirty, n_az):
                            continue
                    inv = 1.0 / cross
                    alpha = (ha * ey - dz * ay) * inv
                    beta = (dz * ax - ha * ex) * inv
                    stats[4] += 1
                    stats[5] += k1 - k0 + 1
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
        if not want_values:
            continue
        # Elevation and distance of the winners.
        for k in range(n_az):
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


@dataclass(frozen=True, eq=False)
class SkymaskResult:
    """Kernel output for P points: ``bin_edge`` (P, n_az) int64 index into the edge set (−1 open
    sky), ``el_deg`` (P, n_az) float32 [deg], ``dist_m`` (P, n_az) float32 horizontal distance [m]."""

    bin_edge: I64
    el_deg: NDArray[np.float32]
    dist_m: NDArray[np.float32]
    stats: dict[str, int] = field(default_factory=dict)


STAT_NAMES = ("blocks_checked", "cells_checked", "edges_tested", "edges_projected", "edges_binned", "bin_updates")
"""Work counters of :func:`skymask` (totals over all points), reported in ``SkymaskResult.stats``."""


def _grid_index(edges_m: F64, cell_m: float, block_cells: int) -> tuple[I64, list[NDArray]]:
    """Sort edges into square cells (by midpoint) grouped into blocks of ``block_cells``² cells.

    Blocks are ordered by distance from the frame origin, cells within a block likewise, edges within
    a cell by index (deterministic). Returns the edge order and the cell and block arrays.
    """
    mx = 0.5 * (edges_m[:, 0] + edges_m[:, 3])
    my = 0.5 * (edges_m[:, 1] + edges_m[:, 4])
    ix = np.floor(mx / cell_m).astype(np.int64)
    iy = np.floor(my / cell_m).astype(np.int64)
    bx = np.floor_divide(ix, block_cells)
    by = np.floor_divide(iy, block_cells)
    bm = block_cells * cell_m
    bcx = (bx + 0.5) * bm
    bcy = (by + 0.5) * bm
    ccx = (ix + 0.5) * cell_m
    ccy = (iy + 0.5) * cell_m
    span_y = iy.max() - iy.min() + 1
    cid = (ix - ix.min()) * span_y + (iy - iy.min())
    bid = (bx - bx.min()) * (by.max() - by.min() + 1) + (by - by.min())
    order = np.lexsort((np.arange(len(mx)), cid, np.hypot(ccx, ccy), bid, np.hypot(bcx, bcy)))
    e = edges_m[order]
    cid_s = cid[order]
    bid_s = bid[order]
    cs = np.flatnonzero(np.r_[True, cid_s[1:] != cid_s[:-1]])
    cell_start = np.r_[cs, len(order)].astype(np.int64)
    ccx_s, ccy_s = ccx[order], ccy[order]
    r_e = np.maximum(np.hypot(e[:, 0] - ccx_s, e[:, 1] - ccy_s), np.hypot(e[:, 3] - ccx_s, e[:, 4] - ccy_s))
    z_e = np.maximum(e[:, 2], e[:, 5])
    cell_cx, cell_cy = ccx_s[cs], ccy_s[cs]
    cell_r = np.maximum.reduceat(r_e, cs)
    cell_z = np.maximum.reduceat(z_e, cs)
    cell_bid = bid_s[cs]
    bs = np.flatnonzero(np.r_[True, cell_bid[1:] != cell_bid[:-1]])
    blk_start = np.r_[bs, len(cs)].astype(np.int64)
    bcx_s, bcy_s = bcx[order][cs], bcy[order][cs]
    blk_cx, blk_cy = bcx_s[bs], bcy_s[bs]
    rb = np.hypot(cell_cx - bcx_s, cell_cy - bcy_s) + cell_r
    blk_r = np.maximum.reduceat(rb, bs)
    blk_z = np.maximum.reduceat(cell_z, bs)
    blk_dc = np.hypot(blk_cx, blk_cy)
    return order, [cell_start, cell_cx, cell_cy, cell_r, cell_z, blk_start, blk_cx, blk_cy, blk_r, blk_z, blk_dc]


CULL_MIN_EDGES = 400
"""Below this many edges :func:`skymask` visits every edge by default (measured: the culls only pay
off for larger models)."""


def skymask(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    edges: EdgeSet,
    n_az: int = 360,
    *,
    cell_m: float = 64.0,
    block_cells: int = 4,
    cull: bool | None = None,
    values: bool = True,
) -> SkymaskResult:
    """The building boundary of each point from an edge set, exact at bin centres.

    ``px_m, py_m, pz_m``: (P,) point positions [m] in the edge set's frame (the kernel's spatial
    grid is centred on the frame origin, so use a frame near the points: the tile frame);
    ``edges``: candidate edges in that frame; ``n_az``: azimuth bins; ``cell_m``: culling grid cell
    size [m], grouped in blocks of ``block_cells``² cells; ``cull``: use the culls (default: when
    there are more than :data:`CULL_MIN_EDGES` edges; below that they cost more than they save),
    ``False`` visits every edge (for checks); ``values=False`` skips ``el_deg``/``dist_m``
    (left 0/inf: the build only needs ``bin_edge``). Returns a :class:`SkymaskResult` whose
    ``bin_edge`` indexes ``edges``.
    """
    if not 1 <= n_az <= 65535:
        raise InputError(f"n_az must be in [1, 65535], got {n_az}")
    if not cell_m > 0:
        raise InputError(f"cell_m must be positive, got {cell_m}")
    px = np.ascontiguousarray(px_m, dtype=np.float64)
    py = np.ascontiguousarray(py_m, dtype=np.float64)
    pz = np.ascontiguousarray(np.broadcast_to(np.asarray(pz_m, dtype=np.float64), px.shape))
    n_p = len(px)
    out_idx = np.full((n_p, n_az), OPEN_SKY, dtype=np.int64)
    out_el = np.zeros((n_p, n_az), dtype=np.float32)
    out_dist = np.full((n_p, n_az), np.inf, dtype=np.float32)
    if n_p == 0 or len(edges) == 0:
        return SkymaskResult(out_idx, out_el, out_dist)
    if cull is None:
        cull = len(edges) > CULL_MIN_EDGES
    stats = np.zeros(8, dtype=np.int64)
    order, grid = _grid_index(edges.edges_m, cell_m, max(1, int(block_cells)))
    th = np.radians(bin_centers_deg(n_az))
    _project_points(
        px, py, pz,
        np.ascontiguousarray(edges.edges_m[order]),
        np.ascontiguousarray(edges.n1[order]),
        np.ascontiguousarray(edges.n2[order]),
        np.ascontiguousarray(edges.always[order]),
        *grid, n_az, np.sin(th), np.cos(th),
        out_idx, out_el, out_dist, bool(cull), bool(values), stats,
    )
    # Back to the caller's edge numbering.
    hit = out_idx >= 0
    out_idx[hit] = order[out_idx[hit]]
    return SkymaskResult(out_idx, out_el, out_dist, dict(zip(STAT_NAMES, (int(v) for v in stats), strict=False)))


# --------------------------------------------------------------------------------------------------
# Ray-cast reference
# --------------------------------------------------------------------------------------------------


class _NumpyRays:
    """A pure-numpy any-hit tester for a fixed set of rays (origin, azimuth) whose elevation varies.

    Möller–Trumbore, two-sided, over (ray, triangle) pairs pre-filtered once by azimuth: a ray can
    only hit a triangle whose azimuth span, seen from the ray's origin, contains the ray's azimuth.
    """

    def __init__(self, v: F64, f: I64, origins: F64, az_rad: F64) -> None:
        self.tri = v[f]  # (T, 3, 3)
        self.origins = origins
        pr: list[I64] = []
        pt: list[I64] = []
        uo, inv = np.unique(origins, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        tri = self.tri
        for oi in range(len(uo)):
            rays = np.flatnonzero(inv == oi)
            o = uo[oi]
            phi = np.arctan2(tri[:, :, 0] - o[0], tri[:, :, 1] - o[1])  # (T, 3) vertex azimuths
            ref = phi[:, :1]
            rel = (phi - ref + np.pi) % (2 * np.pi) - np.pi
            lo = ref[:, 0] + rel.min(axis=1)
            width = rel.max(axis=1) - rel.min(axis=1)
            wide = width > np.pi * 0.999  # the triangle surrounds the origin's vertical: always test
            dd = (az_rad[rays][:, None] - lo[None, :]) % (2 * np.pi)
            ok = (dd <= width[None, :] + 1e-9) | wide[None, :]
            rr, tt = np.nonzero(ok)
            pr.append(rays[rr])
            pt.append(tt)
        pair_r = np.concatenate(pr) if pr else np.zeros(0, dtype=np.int64)
        pair_t = np.concatenate(pt) if pt else np.zeros(0, dtype=np.int64)
        order = np.argsort(pair_r, kind="stable")
        self.pair_t = pair_t[order]
        self.counts = np.bincount(pair_r, minlength=len(origins))
        self.starts = np.cumsum(self.counts) - self.counts

    def any_hit(self, sel: I64, d: F64) -> NDArray[np.bool_]:
        """Whether rays ``sel`` with unit directions ``d`` (len(sel), 3) hit any triangle."""
        cnt = self.counts[sel]
        total = int(cnt.sum())
        out = np.zeros(len(sel), dtype=bool)
        if total == 0:
            return out
        local = np.repeat(np.arange(len(sel)), cnt)
        offs = np.arange(total) - np.repeat(np.cumsum(cnt) - cnt, cnt) + np.repeat(self.starts[sel], cnt)
        tri = self.tri[self.pair_t[offs]]
        o = self.origins[sel][local]
        dv = d[local]
        t0 = tri[:, 0]
        e1 = tri[:, 1] - t0
        e2 = tri[:, 2] - t0
        pv = np.cross(dv, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > 1e-12
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o - t0
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        w = np.einsum("ij,ij->i", dv, qv) * inv
        t = np.einsum("ij,ij->i", e2, qv) * inv
        hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 1e-6)
        np.logical_or.at(out, local, hit)
        return out


def raycast_reference(
    px_m: F64,
    py_m: F64,
    pz_m: F64,
    vertices_m: F64,
    faces: I64,
    n_az: int = 360,
    *,
    engine: str = "auto",
    tol_deg: float = 1e-3,
    scan_deg: float = 0.25,
    low_el_deg: float = 5.0,
    low_scan_deg: float = 0.05,
    max_el_deg: float = 89.9,
    probe_el_deg: F64 | None = None,
) -> NDArray[np.float64]:
    """Reference boundary elevations [deg] by ray casting: (P, n_az) float64.

    For each point and bin-centre azimuth: a downward scan for the highest elevation whose ray hits
    the triangles (steps of ``scan_deg``, ``low_scan_deg`` below ``low_el_deg``, where far buildings
    are thin in elevation), then a binary search to ``tol_deg`` above it. Exact unless a surface
    thinner than the scan step in elevation floats above the last hit (e.g. a sliver of an open
    mesh). 0 if no ray hits. ``probe_el_deg`` (P, n_az): extra elevations to test, e.g. just below
    a kernel's answer: a hit is proof of geometry at that elevation, so probes can only raise the
    reference towards the truth (never above it); the scan still finds anything higher. ``engine``: "embree" (trimesh + embreex),
    "numpy" (pure fallback) or "auto" (embree when installed). Resolution ``tol_deg``.
    """
    px = np.asarray(px_m, dtype=np.float64)
    py = np.asarray(py_m, dtype=np.float64)
    pz = np.broadcast_to(np.asarray(pz_m, dtype=np.float64), px.shape)
    v = np.asarray(vertices_m, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    n_p = len(px)
    az = np.radians(bin_centers_deg(n_az))
    origins = np.repeat(np.column_stack([px, py, pz]), n_az, axis=0)
    az_r = np.tile(az, n_p)
    if len(f) == 0 or n_p == 0:
        return np.zeros((n_p, n_az))
    if engine == "auto":
        try:
            import embreex  # noqa: F401

            engine = "embree"
        except ImportError:
            engine = "numpy"
    if engine == "embree":
        import trimesh
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        rmi = RayMeshIntersector(trimesh.Trimesh(v, f, process=False))

        def any_hit(sel: I64, d: F64) -> NDArray[np.bool_]:
            return np.asarray(rmi.intersects_any(origins[sel], d), dtype=bool)
    elif engine == "numpy":
        any_hit = _NumpyRays(v, f, origins, az_r).any_hit
    else:
        raise InputError(f"engine must be 'auto', 'embree' or 'numpy', got {engine!r}")

    def hit(el_rad: F64, sel: I64) -> NDArray[np.bool_]:
        if len(sel) == 0:
            return np.zeros(0, dtype=bool)
        c = np.cos(el_rad)
        d = np.column_stack([np.sin(az_r[sel]) * c, np.cos(az_r[sel]) * c, np.sin(el_rad)])
        return any_hit(sel, d)

    # 1. Scan downwards in steps of scan_deg for the highest elevation that hits (terrain can put a
    #    building's base above a point, so the hits need not start at the horizon).
    n_r = len(az_r)
    low = min(low_el_deg, max_el_deg)
    samples_deg = np.unique(np.concatenate([
        np.arange(0.0, low, low_scan_deg), np.arange(low, max_el_deg, scan_deg), [max_el_deg]
    ]))
    samples = np.radians(samples_deg)
    top = np.full(n_r, -1, dtype=np.int64)
    for j in range(len(samples) - 1, -1, -1):
        sel = np.flatnonzero(top < 0)
        if len(sel) == 0:
            break
        h = hit(np.full(len(sel), samples[j]), sel)
        top[sel[h]] = j
    # 2. Binary search between the highest hitting sample and the next one.
    found = top >= 0
    if probe_el_deg is not None:
        # Extra samples (e.g. just below another kernel's answer): a hit proves geometry there, so
        # the highest hit can only move up towards the truth; the binary search then refines above it.
        probe = np.radians(np.asarray(probe_el_deg, dtype=np.float64).reshape(-1))
        cand = np.flatnonzero((probe > 0) & (probe < samples[-1]) & (~found | (probe > samples[np.maximum(top, 0)])))
        h = hit(probe[cand], cand)
        ph = cand[h]
        top[ph] = np.searchsorted(samples, probe[ph], side="right") - 1
        found = top >= 0
        lo_probe = np.full(n_r, -1.0)
        lo_probe[ph] = probe[ph]
    else:
        lo_probe = np.full(n_r, -1.0)
    at_max = top == len(samples) - 1
    lo = np.where(found, np.maximum(samples[np.maximum(top, 0)], lo_probe), 0.0)
    hi = np.where(found & ~at_max, samples[np.minimum(top + 1, len(samples) - 1)], lo)
    active = np.flatnonzero(found & ~at_max)
    n_iter = max(1, math.ceil(math.log2(max(scan_deg, low_scan_deg, tol_deg) / tol_deg)))
    for _ in range(n_iter):
        if len(active) == 0:
            break
        mid = 0.5 * (lo[active] + hi[active])
        h = hit(mid, active)
        lo[active[h]] = mid[h]
        hi[active[~h]] = mid[~h]
    el = np.where(found, np.degrees(0.5 * (lo + hi)), 0.0)
    return el.reshape(n_p, n_az)
