"""Raw buildings (:class:`~shadowmatch.worker.loaders.common.RawBuilding`, already in the local frame)
into :class:`~shadowmatch.worker.model.Building`: prisms stood on the terrain, surface models as prisms
or triangle meshes, meshes with their footprints. Degenerate polygons are skipped and counted in the
file's ``RawFile.skipped`` (see :mod:`shadowmatch.worker.loaders`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.worker.loaders.common import (
    RawBuilding,
    RawFile,
    drop_closing,
    newell_normal,
    polygon2d,
    ring_problem,
)
from shadowmatch.worker.model import Building, Terrain
from shadowmatch.worker.plausible import (
    MAX_FOOTPRINT_WIDTH_M,
    SKIP_FOOTPRINT,
    SKIP_TANGLE,
    TangledRingError,
    footprint_width_m,
    height_problem,
)

__all__ = ["mesh_building", "prism_building", "surface_building", "triangulate_polygon"]


def prism_building(raw: RawFile, rb: RawBuilding, terrain: Terrain) -> Building | None:
    """A prism (KML, footprints) standing on ``terrain``: base at the lowest ground under its footprint plus
    ``base_rel_m`` (or ``base_abs_m``), roof at the mean ground plus ``roof_rel_m`` (or ``roof_abs_m``)."""
    import shapely

    feature = f"{rb.id!r}"
    polys = []
    for idx in rb.footprints:
        rings = _clean_rings(raw, idx, feature)
        if rings is None:
            continue
        try:
            p = polygon2d(rings)
        except TangledRingError:
            raw.skip(SKIP_TANGLE, feature)
            continue
        if p is None:
            raw.skip("zero area", feature)
            continue
        if not shapely.Polygon(rings[0][:, :2]).is_valid:
            raw.notes.append(f"{raw.path.name}: {feature}: self-intersecting footprint repaired (make_valid)")
        polys.append(p)
    if not polys:
        return None
    fp = polys[0] if len(polys) == 1 else shapely.union_all(polys, grid_size=1e-3)
    if footprint_width_m(fp) > MAX_FOOTPRINT_WIDTH_M:
        raw.skip(SKIP_FOOTPRINT, feature)
        return None
    # terrain under the footprint: at its outer vertices (closing vertices dropped) and an inner point
    exteriors = [p.exterior for p in getattr(fp, "geoms", [fp])]
    ext = np.concatenate(
        [np.asarray(r.coords)[:-1, :2] for r in exteriors] + [np.asarray(fp.representative_point().coords)[:, :2]]
    )
    g = terrain.height_at(ext[:, 0], ext[:, 1])
    ground_min, ground_mean = float(np.min(g)), float(np.mean(g))
    if rb.base_abs_m is not None:
        base = rb.base_abs_m
    else:
        base = ground_min + rb.base_rel_m
    if rb.roof_abs_m is not None:
        roof = rb.roof_abs_m
    elif rb.roof_rel_m is not None:
        roof = ground_mean + rb.roof_rel_m
    else:
        raw.skip("no roof height", feature)
        return None
    problem = height_problem(float(base), float(roof))
    if problem:
        raw.skip(problem, feature)
        return None
    if roof <= base + 1e-3:
        raw.skip("roof not above its base", feature)
        return None
    return Building(id=rb.id, footprint=fp, base_h_m=float(base), roof_h_m=float(roof), attributes=dict(rb.attributes))



def surface_building(raw: RawFile, rb: RawBuilding, ground_out: list[F64]) -> Building | None:
    """A building given by planar surfaces (CityJSON, CityGML): an LoD1 prism when ``rb.try_prism`` and
    the surfaces are an extruded footprint, else a triangulated mesh. Its ground surfaces (or, without
    any, its lowest vertices) go to ``ground_out`` as terrain samples."""
    feature = f"{rb.id!r}"
    polys = _planar_polygons(raw, rb, feature)
    if not polys:
        raw.skip("building without a valid surface", feature)
        return None
    allv = np.concatenate([r for rings, _, _ in polys for r in rings], axis=0)
    zmin, zmax = float(allv[:, 2].min()), float(allv[:, 2].max())
    problem = height_problem(zmin, zmax)
    if problem is None and footprint_width_m_xy(allv) > MAX_FOOTPRINT_WIDTH_M:
        problem = SKIP_FOOTPRINT
    if problem:
        raw.skip(problem, feature)
        return None
    ground_polys = [rings for rings, sem, _ in polys if sem == "GroundSurface"]
    for rings in ground_polys:
        ground_out.append(rings[0])
    if not ground_polys:  # the building's base ring(s) as terrain samples
        low = allv[np.abs(allv[:, 2] - zmin) < 0.05]
        ground_out.append(low)
    attrs = dict(rb.attributes)
    if rb.try_prism and zmax - zmin > 0.01:
        fp = _prism_footprint(polys, zmin, zmax)
        if fp is not None:
            return Building(id=rb.id, footprint=fp, base_h_m=zmin, roof_h_m=zmax, attributes=attrs)
    tri = _triangulated(raw, polys, feature)
    if tri is None:
        raw.skip("building without a valid surface", feature)
        return None
    v, f = tri
    fp = _union_footprint(ground_polys)
    if fp is None:
        fp = _footprint_from_triangles(v, f)
    if fp is None:
        raw.skip("zero footprint area (vertical surfaces only)", feature)
        return None
    return Building(
        id=rb.id, footprint=fp, base_h_m=zmin, roof_h_m=None, mesh_vertices_m=v, mesh_faces=f, attributes=attrs
    )


_Polygon3 = tuple[list[F64], str | None, F64]
"""A planar polygon of a surface model: its rings (local metres, exterior first), its semantic (e.g.
'GroundSurface') and its unit normal."""


def _planar_polygons(raw: RawFile, rb: RawBuilding, feature: str) -> list[_Polygon3]:
    """The building's valid surfaces (degenerate ones skipped and counted)."""
    polys: list[_Polygon3] = []
    for s in rb.surfaces:
        rings = _clean_rings(raw, s.rings, feature)
        if rings is None:
            continue
        nrm = newell_normal(rings[0])
        area = 0.5 * float(np.linalg.norm(nrm))
        if area < 1e-4:
            raw.skip("zero area", feature)
            continue
        polys.append((rings, s.semantic, nrm / (2.0 * area)))
    return polys


def footprint_width_m_xy(v_m: F64) -> float:
    """East/north extent [m] (the larger) of (k, ≥2) local points."""
    if len(v_m) == 0:
        return 0.0
    ext = v_m[:, :2].max(axis=0) - v_m[:, :2].min(axis=0)
    return float(ext.max())


def _prism_footprint(polys: list[_Polygon3], zmin: float, zmax: float) -> Any:
    """The footprint when the surfaces are an extruded footprint (horizontal roofs at ``zmax``, floors at
    ``zmin``, vertical walls: an LoD1 prism), else None."""
    import shapely

    tops: list[Any] = []
    for rings, _, unit in polys:
        nz = abs(float(unit[2]))
        z = rings[0][:, 2]
        if nz > 0.999:
            if np.ptp(z) > 0.05:
                return None
            if abs(float(z.mean()) - zmax) < 0.05:
                p = _polygon_or_none(rings)
                if p is not None:
                    tops.append(p)
            elif abs(float(z.mean()) - zmin) >= 0.05:
                return None
        elif nz > 0.02:
            return None
    if not tops:
        return None
    fp = tops[0] if len(tops) == 1 else shapely.union_all(tops, grid_size=1e-3)
    if not fp.is_empty and fp.area > 1e-6:
        return fp
    return None


def _triangulated(raw: RawFile, polys: list[_Polygon3], feature: str) -> tuple[F64, I64] | None:
    """The surfaces as one triangle mesh (vertices, faces); None if no polygon triangulates."""
    verts: list[F64] = []
    faces: list[I64] = []
    off = 0
    for rings, _, _ in polys:
        tri = triangulate_polygon(rings)
        n = sum(len(r) for r in rings)
        if len(tri):
            verts.append(np.concatenate(rings, axis=0))
            faces.append(tri + off)
            off += n
        else:
            raw.skip("polygon that does not triangulate", feature)
    if not faces:
        return None
    return np.concatenate(verts, axis=0), np.concatenate(faces, axis=0)


def _polygon_or_none(rings: list[F64]) -> Any:
    """:func:`polygon2d`, None also for a ring too tangled to repair."""
    try:
        return polygon2d(rings)
    except TangledRingError:
        return None


def _union_footprint(ground_polys: list[list[F64]]) -> Any:
    """The union of the ground surfaces as a footprint, None without any (or when it is empty)."""
    import shapely

    if not ground_polys:
        return None
    gp = [p for p in (_polygon_or_none(r) for r in ground_polys) if p is not None]
    if not gp:
        return None
    fp = shapely.union_all(gp, grid_size=1e-3)
    return None if fp.is_empty else fp


def mesh_building(raw: RawFile, rb: RawBuilding, ground_out: list[F64]) -> Building | None:
    """A building given as a triangle mesh (OBJ/PLY/glTF components); its base vertices go to
    ``ground_out``."""
    assert rb.mesh_array is not None and rb.mesh_faces is not None
    v = raw.arrays[rb.mesh_array]
    feature = f"{rb.id!r}"
    if not np.all(np.isfinite(v)):
        raw.skip("NaN or infinite coordinate", feature)
        return None
    problem = height_problem(float(v[:, 2].min()), float(v[:, 2].max())) if len(v) else None
    if problem is None and footprint_width_m_xy(v) > MAX_FOOTPRINT_WIDTH_M:
        problem = SKIP_FOOTPRINT
    if problem:
        raw.skip(problem, feature)
        return None
    f = rb.mesh_faces
    fp = _footprint_from_triangles(v, f)
    if fp is None:
        raw.skip("zero footprint area (vertical surfaces only)", feature)
        return None
    zmin = float(v[:, 2].min())
    low = v[np.abs(v[:, 2] - zmin) < 0.05]
    ground_out.append(low)
    return Building(
        id=rb.id, footprint=fp, base_h_m=zmin, mesh_vertices_m=np.ascontiguousarray(v), mesh_faces=f,
        attributes=dict(rb.attributes),
    )



def _clean_rings(raw: RawFile, idx: list[int], feature: str) -> list[F64] | None:
    """Rings (local metres) of one polygon without closing vertices; None (and counted) if degenerate."""
    rings = [drop_closing(raw.arrays[i]) for i in idx]
    prob = ring_problem(rings[0]) if len(rings[0]) else "fewer than 3 distinct vertices"
    if prob:
        raw.skip(prob, feature)
        return None
    good = [rings[0]]
    for r in rings[1:]:
        if len(r) == 0 or ring_problem(r):
            raw.skip(f"inner ring: {ring_problem(r) if len(r) else 'empty'}", feature)
            continue
        good.append(r)
    return good


def triangulate_polygon(rings: list[F64]) -> I64:
    """Triangles (t, 3) int64 indexing the concatenated ``rings`` [(k, 3) each, exterior first].

    Each planar polygon is projected onto the coordinate plane most parallel to it (dropping the
    dominant component of its Newell normal) and triangulated with mapbox-earcut, holes included.
    """
    import mapbox_earcut

    allv = np.concatenate(rings, axis=0)
    nrm = newell_normal(rings[0])
    drop = int(np.argmax(np.abs(nrm)))
    keep = [i for i in range(3) if i != drop]
    v2 = np.ascontiguousarray(allv[:, keep], dtype=np.float64)
    v2 = v2 - v2.mean(axis=0)
    ends = np.cumsum([len(r) for r in rings]).astype(np.uint32)
    tri = np.asarray(mapbox_earcut.triangulate_float64(v2, ends), dtype=np.int64).reshape(-1, 3)
    return tri


def _footprint_from_triangles(v: F64, f: I64) -> Any:
    import shapely

    tri2 = v[f][:, :, :2]
    a = 0.5 * np.abs(
        (tri2[:, 1, 0] - tri2[:, 0, 0]) * (tri2[:, 2, 1] - tri2[:, 0, 1])
        - (tri2[:, 2, 0] - tri2[:, 0, 0]) * (tri2[:, 1, 1] - tri2[:, 0, 1])
    )
    tri2 = tri2[a > 1e-6]
    if len(tri2) == 0:
        return None
    u = shapely.union_all(shapely.polygons(tri2), grid_size=1e-3)
    if u.is_empty or u.area <= 1e-6:
        return None
    return u
