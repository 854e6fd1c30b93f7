"""Candidate edges of a city model, with the normals of their silhouette test.

**Why edges are enough.** Along the vertical half-plane through a point P at azimuth θ, the
intersection with a planar face is a segment, and tan(el) = h / d along it is a linear-fractional
function of the position on the segment, hence monotonic: its maximum is at an end, which lies on a
face edge. So the highest point on a ray is on some edge, and the skymask kernel
(:mod:`shadowmatch.worker.kernel`) only projects edges:

- *prisms* (LoD1 extruded footprints): the wall top edges; the roof is flat, so its interior edges
  never win;
- *meshes* (LoD2 roofs, OBJ/PLY/glTF): the deduplicated triangle edges.

**Silhouette normals.** An edge can hold the maximum only if its two adjacent faces lie on the same
side of the plane through P and the edge (otherwise elevation keeps rising across it). With the
third vertices C1, C2 of the two faces, the side of Ci is ``Ni·(A − P)`` with
``Ni = (B − A) × (Ci − A)`` (a signed tetrahedron volume, independent of face winding): an
:class:`EdgeSet` carries N1 and N2 per edge, so the test is two dot products per point and edge.
Coplanar neighbours (triangulation diagonals) always fail it; boundary and non-manifold edges are
always kept. For a prism wall top edge C1 is below the edge (the wall) and C2 on the roof: only walls
facing the point pass, as it should be.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64, I64, Bool
from shadowmatch.core.errors import ModelError

__all__ = ["EdgeSet", "mesh_edges", "model_edges", "prism_edges"]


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
    always: Bool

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

    def subset(self, mask: Bool | I64) -> EdgeSet:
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


def prisms_edges(footprints: object, roof_h_m: F64) -> tuple[EdgeSet, I64]:
    """:func:`prism_edges` of many prisms at once, vectorised (shapely 2 array functions and numpy):
    ``footprints`` (n,) shapely Polygons/MultiPolygons [m], ``roof_h_m`` (n,) [m]. Returns the edges, in the
    order :func:`prism_edges` gives them prism after prism, and the prism each edge belongs to."""
    import shapely

    fps = np.asarray(footprints, dtype=object)
    roof = np.asarray(roof_h_m, dtype=np.float64)
    if len(fps) == 0:
        return EdgeSet.empty(), np.zeros(0, dtype=np.int64)
    parts, part_of = shapely.get_parts(fps, return_index=True)
    poly = shapely.get_type_id(parts) == 3
    parts, part_of = parts[poly], part_of[poly]
    rings, ring_part = shapely.get_rings(parts, return_index=True)
    # exterior first in each polygon: get_rings returns them in that order
    is_ext = np.r_[True, ring_part[1:] != ring_part[:-1]]
    xy, vr = shapely.get_coordinates(rings, return_index=True)
    n_v = np.bincount(vr, minlength=len(rings))
    start = np.r_[0, np.cumsum(n_v)[:-1]]
    # orient as shapely's orient(sign=1): exteriors counter-clockwise, interiors clockwise (signed area, shoelace)
    nxt = np.minimum(np.arange(len(xy)) + 1, len(xy) - 1)
    cross = xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1]
    last = start + n_v - 1
    cross[last] = 0.0  # the closing vertex repeats the first: no term from it to the next ring
    area2 = np.add.reduceat(cross, start) if len(start) else np.zeros(0)
    flip = np.where(is_ext, area2 < 0, area2 > 0)
    # reversed rings: the closed coordinate list read backwards (shapely's orient reverses it the same way)
    pos = np.arange(len(xy)) - np.repeat(start, n_v)
    src = np.where(np.repeat(flip, n_v), np.repeat(start + n_v - 1, n_v) - pos, np.arange(len(xy)))
    xy = xy[src]
    # edges: consecutive vertices of each closed ring; rings of fewer than 3 distinct vertices give none
    ok_ring = n_v - 1 >= 3
    a_idx = np.flatnonzero(np.repeat(ok_ring, n_v) & (pos < np.repeat(n_v - 1, n_v)))
    a = xy[a_idx]
    b = xy[a_idx + 1]
    ex = b[:, 0] - a[:, 0]
    ey = b[:, 1] - a[:, 1]
    length = np.hypot(ex, ey)
    keep = length > 1e-6
    a, b, ex, ey, length, a_idx = a[keep], b[keep], ex[keep], ey[keep], length[keep], a_idx[keep]
    owner = part_of[ring_part[vr[a_idx]]]
    n = len(a)
    z = roof[owner]
    edges = np.column_stack([a[:, 0], a[:, 1], z, b[:, 0], b[:, 1], z])
    e3 = np.column_stack([ex, ey, np.zeros(n)])
    down = np.tile([0.0, 0.0, -1.0], (n, 1))
    left = np.column_stack([-ey, ex, np.zeros(n)]) / length[:, None]  # towards the roof
    return EdgeSet(edges, np.cross(e3, down), np.cross(e3, left), np.zeros(n, dtype=bool)), owner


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
    """Every candidate edge of a :class:`~shadowmatch.worker.model.CityModel` in its local frame, building
    after building (the prisms' all at once: :func:`prisms_edges`)."""
    blds = model.buildings  # type: ignore[attr-defined]
    prisms = [i for i, b in enumerate(blds) if b.mesh_vertices_m is None and b.roof_h_m is not None]
    pe, p_owner = prisms_edges([blds[i].footprint for i in prisms], np.array([float(blds[i].roof_h_m) for i in prisms]))
    parts: list[EdgeSet] = [pe]
    owner: list[I64] = [np.asarray(prisms, dtype=np.int64)[p_owner]]
    for i, b in enumerate(blds):
        if b.mesh_vertices_m is not None and b.mesh_faces is not None:
            me = mesh_edges(b.mesh_vertices_m, b.mesh_faces)
            parts.append(me)
            owner.append(np.full(len(me), i, dtype=np.int64))
    allset = EdgeSet.concat(parts)
    if len(parts) == 1 or not len(allset):
        return allset
    return allset.subset(np.argsort(np.concatenate(owner), kind="stable"))
