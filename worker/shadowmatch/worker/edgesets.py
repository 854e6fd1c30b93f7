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

import math
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64, I64, Bool
from shadowmatch.core.errors import ModelError

__all__ = ["HIDDEN_STRIP_M", "EdgeSet", "HiddenEdges", "hidden_prism_edges", "mesh_edges", "model_edges", "model_hidden_edges", "prism_edges"]

HIDDEN_STRIP_M = 0.01
"""Width [m] of the strip outside a prism edge that :func:`hidden_prism_edges` requires another footprint to cover."""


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


def hidden_prism_edges(footprints: object, roof_h_m: F64, edges: EdgeSet, owner: I64,
                       strip_m: float = HIDDEN_STRIP_M) -> Bool:
    """The prism wall top edges that no point outside every footprint can see win a bin (a mask over ``edges``):
    those whose outer side is roofed over by another prism at least as tall, i.e. whose strip of width
    ``strip_m`` [m] outside the edge lies within one other footprint with a roof at least as high.

    **Why they never win** (for points outside every footprint, the build's outdoor points): a ray from such
    a point P that meets the edge at X (distance d) arrives through the edge's own footprint or through the
    other one (the strip), so it entered one of them at a point Y nearer than X (d' < d), on a wall top edge
    of a prism at least as tall: tan(el) there is higher, (h' − z_P)/d' > (h − z_P)/d for an edge above P.
    That edge passes the silhouette test (P is outside its footprint and below its top); if it is itself one
    of these, the same holds again nearer, so some edge that is kept is strictly higher in that bin. The
    boundaries of the edge set without them are the same, and the same edges win.

    This holds for walls that are vertical in the frame of the points. In the kernel's tile frame a prism's
    walls lean by the angle between the model origin's vertical and the tile's (their distance over the
    Earth's radius: 3.7 mm at 118 m, 200 m from the origin), so a point within millimetres of a wall can lie
    under it; :class:`HiddenEdges` keeps the edges of footprints that near a point. And it needs rays that
    cannot slip between two edges: the kernel's ray–segment test (exact at bin centres, in floating point) can
    miss both edges at a covering prism's vertex, so a ray through that vertex reaches a hidden edge (measured:
    one bin of one point on one of 40 Shinjuku tiles). That is why the build does not use this (docs/worker.md,
    "Prism edges hidden from outdoors"). ``footprints``,
    ``roof_h_m`` (n,) the prisms, ``edges`` and ``owner`` as :func:`prisms_edges` returns them (model frame)."""
    return _hidden_pairs(footprints, roof_h_m, edges, owner, strip_m)[0]


def _hidden_pairs(footprints: object, roof_h_m: F64, edges: EdgeSet, owner: I64,
                  strip_m: float = HIDDEN_STRIP_M) -> tuple[Bool, I64, I64]:
    """:func:`hidden_prism_edges` and, for the hidden edges, the prisms they depend on: (hidden, pair_edge,
    pair_prism) with every hidden edge paired with its own prism and every taller prism that meets its strip."""
    import shapely

    fps = np.asarray(footprints, dtype=object)
    n = len(edges)
    hidden = np.zeros(n, dtype=bool)
    if n == 0 or len(fps) < 2:
        return hidden, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ok = ~shapely.is_missing(fps) & ~shapely.is_empty(fps)
    bad = ok & ~shapely.is_valid(np.where(ok, fps, None))
    if bad.any():
        fps = fps.copy()
        fps[bad] = shapely.make_valid(fps[bad])
    e = edges.edges_m
    a, b = e[:, 0:2], e[:, 3:5]
    d = b - a
    out = np.column_stack([d[:, 1], -d[:, 0]]) / np.hypot(d[:, 0], d[:, 1])[:, None] * strip_m  # right: outside
    ring = np.stack([a, b, b + out, a + out, a], axis=1)
    strips = shapely.polygons(ring)
    tree = shapely.STRtree(np.where(ok, fps, None))
    roof = np.asarray(roof_h_m, dtype=np.float64)
    own = np.asarray(owner, dtype=np.int64)
    si, fi = tree.query(strips, predicate="intersects")
    tall = (fi != own[si]) & (roof[fi] >= e[si, 2])
    order = np.lexsort((fi[tall], si[tall]))
    si, fi = si[tall][order], fi[tall][order]
    within = shapely.within(strips[si], fps[fi])
    hidden[si[within]] = True  # one footprint covers the strip
    all_si, all_fi = si, fi
    # the others: covered by the union of the taller footprints that meet it (one union per edge: those
    # with at least two such footprints and not yet hidden)
    rest = ~hidden[si]
    si, fi = si[rest], fi[rest]
    if len(si):
        first = np.flatnonzero(np.r_[True, si[1:] != si[:-1]])
        n_c = np.diff(np.r_[first, len(si)])
        for a, k in zip(first[n_c >= 2], n_c[n_c >= 2], strict=True):
            s_ = strips[si[a]]
            if shapely.difference(s_, shapely.union_all(fps[fi[a:a + k]])).is_empty:
                hidden[si[a]] = True
    h_idx = np.flatnonzero(hidden)
    dep = hidden[all_si]
    return (hidden, np.r_[h_idx, all_si[dep]].astype(np.int64),
            np.r_[own[h_idx], all_fi[dep]].astype(np.int64))


EARTH_RADIUS_M = 6.3e6
"""A lower bound of the Earth's radii of curvature [m] (for the lean of walls between frames)."""


@dataclass(eq=False)
class HiddenEdges:
    """The prism edges of a model that no outdoor point sees win (:func:`hidden_prism_edges`; not used by the
    build, see there).

    ``hidden`` (E,) over :func:`model_edges`' edges; ``pair_edge``, ``pair_prism`` which prism each hidden edge
    depends on (its own and those that cover it); ``footprints`` the prisms' footprints (model frame);
    ``margin_m`` the lean of a wall between the model frame and any tile frame, bounded over the model:
    2 · (height range + 10 m) · (largest distance from the origin + 100 m) / :data:`EARTH_RADIUS_M` + 1 mm.
    :meth:`drop` gives, for a tile's points, the edges that may be left out: the hidden ones whose prisms are
    all farther than ``margin_m`` from every point, so no point lies under one of their leaning walls."""

    hidden: Bool
    pair_edge: I64
    pair_prism: I64
    footprints: object
    margin_m: float
    _tree: object = None

    def drop(self, east_m: F64, north_m: F64) -> Bool:
        """(E,) the edges to leave out for points at model-frame ``east_m``, ``north_m`` [m]."""
        import shapely

        if not self.hidden.any() or len(east_m) == 0:
            return self.hidden
        if self._tree is None:
            self._tree = shapely.STRtree(self.footprints)
        near = self._tree.query(shapely.points(east_m, north_m), predicate="dwithin",  # type: ignore[attr-defined]
                                distance=self.margin_m)[1]
        if len(near) == 0:
            return self.hidden
        touched = np.zeros(len(self.footprints), dtype=bool)  # type: ignore[arg-type]
        touched[near] = True
        out = self.hidden.copy()
        out[self.pair_edge[touched[self.pair_prism]]] = False
        return out

    def __getstate__(self) -> dict[str, object]:  # the tree is rebuilt where it is used (worker processes)
        return {**self.__dict__, "_tree": None}


def model_hidden_edges(model: object) -> HiddenEdges:
    """The :class:`HiddenEdges` of a model's prisms, over the edges of :func:`model_edges` (in its order)."""
    import shapely

    blds = model.buildings  # type: ignore[attr-defined]
    prisms = [i for i, b in enumerate(blds) if b.mesh_vertices_m is None and b.roof_h_m is not None]
    fps = np.empty(len(prisms), dtype=object)
    fps[:] = [blds[i].footprint for i in prisms]
    roof = np.array([float(blds[i].roof_h_m) for i in prisms])
    pe, p_owner = prisms_edges(fps, roof)
    hidden_p, pair_e, pair_p = _hidden_pairs(fps, roof, pe, p_owner)
    pos = _prism_positions(model)
    n = len(pos)
    hidden = np.zeros(n, dtype=bool)
    inv = np.full(len(pe), -1, dtype=np.int64)
    is_p = pos >= 0
    hidden[is_p] = hidden_p[pos[is_p]]
    inv[pos[is_p]] = np.flatnonzero(is_p)
    ok = ~shapely.is_missing(fps)
    if len(prisms):
        base = np.array([float(blds[i].base_h_m) for i in prisms])
        b = shapely.bounds(fps[ok])
        reach = float(np.nanmax(np.abs(b))) * math.sqrt(2.0) + 100.0 if len(b) else 100.0
        span = float(np.nanmax(roof) - min(float(np.nanmin(roof)), float(np.nanmin(base)), 0.0)) + 10.0
    else:
        reach, span = 100.0, 10.0
    margin = 2.0 * span * reach / EARTH_RADIUS_M + 1e-3
    valid = fps.copy()
    bad = ok & ~shapely.is_valid(np.where(ok, fps, None))
    if bad.any():
        valid[bad] = shapely.make_valid(fps[bad])
    return HiddenEdges(hidden, inv[pair_e], pair_p, np.where(ok, valid, None), margin)


def _prism_positions(model: object) -> I64:
    """For each edge of :func:`model_edges` (in its order), its index among the prisms' edges
    (:func:`prisms_edges` of the model's prisms, in model order), −1 for a mesh edge."""
    blds = model.buildings  # type: ignore[attr-defined]
    prisms = [i for i, b in enumerate(blds) if b.mesh_vertices_m is None and b.roof_h_m is not None]
    _, p_owner = prisms_edges([blds[i].footprint for i in prisms], np.array([float(blds[i].roof_h_m) for i in prisms]))
    owner = [np.asarray(prisms, dtype=np.int64)[p_owner]]
    pos = [np.arange(len(p_owner), dtype=np.int64)]
    for i, b in enumerate(blds):
        if b.mesh_vertices_m is not None and b.mesh_faces is not None:
            n = len(mesh_edges(b.mesh_vertices_m, b.mesh_faces))
            owner.append(np.full(n, i, dtype=np.int64))
            pos.append(np.full(n, -1, dtype=np.int64))
    allpos = np.concatenate(pos)
    if len(pos) == 1 or not len(allpos):
        return allpos
    return allpos[np.argsort(np.concatenate(owner), kind="stable")]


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
