"""The ray-cast reference that checks the skymask kernel: boundaries by casting rays at the model's
triangles.

For each point and bin-centre azimuth, :func:`raycast_reference` scans down for the highest
elevation whose ray still hits the model's triangles (:func:`model_triangles`) and refines it by
bisection: Embree via trimesh when ``embreex`` is installed, else a pure-numpy Möller–Trumbore
fallback (:class:`_NumpyRays`). Slow and independent of the kernel's edge projection: the tests
compare the two (docs/worker.md, "Ray-cast reference").
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from shadowmatch.core.arrays import F64, I64, Bool
from shadowmatch.core.errors import InputError
from shadowmatch.core.tiles.edges import bin_centers_deg

__all__ = ["model_triangles", "raycast_reference"]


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

    def any_hit(self, sel: I64, d: F64) -> Bool:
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
) -> F64:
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
    any_hit = _any_hit_tester(engine, v, f, origins, az_r)

    def hit(el_rad: F64, sel: I64) -> Bool:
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
    top = _highest_hit(hit, samples, n_r)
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


def _any_hit_tester(engine: str, v: F64, f: I64, origins: F64, az_r: F64) -> Callable[[I64, F64], Bool]:
    """``any_hit(sel, d)``: whether rays ``sel`` (from ``origins``, at azimuths ``az_r``) with unit
    directions ``d`` hit any triangle; ``engine`` "embree", "numpy" or "auto" (embree when installed)."""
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

        def any_hit(sel: I64, d: F64) -> Bool:
            return np.asarray(rmi.intersects_any(origins[sel], d), dtype=bool)

        return any_hit
    if engine == "numpy":
        return _NumpyRays(v, f, origins, az_r).any_hit
    raise InputError(f"engine must be 'auto', 'embree' or 'numpy', got {engine!r}")


def _highest_hit(hit: Callable[[F64, I64], Bool], samples: F64, n_r: int) -> I64:
    """Per ray, the index of the highest elevation of ``samples`` [rad] (ascending) whose ray hits, −1
    for none: scanning down, each ray stops at its first hit."""
    top = np.full(n_r, -1, dtype=np.int64)
    for j in range(len(samples) - 1, -1, -1):
        sel = np.flatnonzero(top < 0)
        if len(sel) == 0:
            break
        h = hit(np.full(len(sel), samples[j]), sel)
        top[sel[h]] = j
    return top
