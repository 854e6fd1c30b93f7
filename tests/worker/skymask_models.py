"""Tiny generated city models for the kernel, grid and build tests (no files needed)."""

from __future__ import annotations

import numpy as np
import shapely
from shapely import affinity

from shadowmatch.worker.model import Building, CityModel, ConstantTerrain

ORIGIN = (22.2995, 114.1752)
"""(lat_deg, lon_deg) of the test models: Hong Kong, like the real TST data."""


def random_boxes(seed: int, n: int = 30, extent_m: float = 150.0) -> list[tuple[object, float]]:
    """Non-overlapping rotated boxes with heights: [(footprint, roof_h_m)]."""
    rng = np.random.default_rng(seed)
    out: list[tuple[object, float]] = []
    for _ in range(n):
        cx, cy = rng.uniform(-extent_m, extent_m, 2)
        w, h = rng.uniform(5, 30, 2)
        p = affinity.rotate(shapely.box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2), rng.uniform(0, 180))
        if any(p.buffer(1.0).intersects(q) for q, _ in out):
            continue
        out.append((p, float(rng.uniform(10, 80))))
    return out


def special_polygons() -> list[tuple[object, float]]:
    """An L-shaped block, a courtyard block (polygon with a hole) and a multipolygon."""
    ell = shapely.Polygon([(200, 0), (240, 0), (240, 15), (215, 15), (215, 40), (200, 40)])
    court = shapely.Polygon(
        [(200, 80), (250, 80), (250, 130), (200, 130)], [[(212, 92), (212, 118), (238, 118), (238, 92)]]
    )
    multi = shapely.MultiPolygon([shapely.box(270, 0, 280, 10), shapely.box(290, 0, 300, 30)])
    return [(ell, 35.0), (court, 42.0), (multi, 25.0)]


def prism_model(seed: int = 0, n: int = 12, extent_m: float = 60.0, ground_h_m: float = 2.0) -> CityModel:
    """A small LoD1 model: rotated boxes about ``ORIGIN`` on flat ground at ``ground_h_m``."""
    blds = [
        Building(id=f"b{i}", footprint=fp, base_h_m=ground_h_m, roof_h_m=ground_h_m + h)
        for i, (fp, h) in enumerate(random_boxes(seed, n, extent_m))
    ]
    return CityModel(ORIGIN[0], ORIGIN[1], blds, terrain=ConstantTerrain(ground_h_m), height_datum="msl")


def gable_meshes(seed: int = 2, n: int = 25, extent_m: float = 100.0) -> tuple[np.ndarray, np.ndarray, list[object]]:
    """Closed gable-roofed house meshes: (vertices (n, 3), faces (m, 3), footprints)."""
    import trimesh

    rng = np.random.default_rng(seed)
    verts, faces, fps = [], [], []
    n0 = 0
    for _ in range(n):
        cx, cy = rng.uniform(-extent_m, extent_m, 2)
        w, h = rng.uniform(8, 25, 2)
        fp = shapely.box(cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
        if any(fp.buffer(2.0).intersects(q) for q in fps):
            continue
        eave = rng.uniform(10, 50)
        corners = np.array([[x, y, z] for x in (-w / 2, w / 2) for y in (-h / 2, h / 2) for z in (0.0, eave)])
        ridge = np.array([[0.0, -h / 2, eave + rng.uniform(2, 8)], [0.0, h / 2, eave + 4.0]])
        hull = trimesh.convex.convex_hull(np.vstack([corners, ridge]))
        hull.apply_translation([cx, cy, 0.0])
        verts.append(hull.vertices)
        faces.append(hull.faces + n0)
        n0 += len(hull.vertices)
        fps.append(fp)
    return np.vstack(verts), np.vstack(faces), fps


def outdoor_points(footprints: list[object], seed: int, n: int, extent_m: float) -> np.ndarray:
    """Random points (k, 2) outside every footprint (by more than 0.5 m)."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-extent_m, extent_m, (n, 2))
    u = shapely.union_all(footprints).buffer(0.5)
    return pts[~shapely.contains_xy(u, pts[:, 0], pts[:, 1])]
