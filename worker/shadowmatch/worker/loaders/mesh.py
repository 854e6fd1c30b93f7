"""Surface meshes (OBJ, PLY, STL, OFF, glTF, GLB) through trimesh, with a declared CRS and origin.

A mesh file carries no CRS, so it needs ``crs=`` (``--crs``); its coordinates are local to
``mesh_origin`` = (x, y, z) in that CRS (default (0, 0, 0): the mesh is in the CRS's own coordinates):
vertex in the CRS = ``mesh_origin`` + vertex. A geographic ``crs`` (EPSG:4326/4979) means the mesh is
in metres east/north/up about ``mesh_origin`` = (lon_deg, lat_deg, h_m). Axes: z up (``up='z'``), or
y up (``up='y'``, glTF's convention: (x, y, z) → (x, −z, y)). Scene graphs are flattened with their
node transforms. Every connected component (faces sharing vertices) is one building; components with
a height extent under 0.5 m are ground (their vertices become terrain points, not buildings);
a building's footprint is the union of its projected triangles (shapely) and its base its lowest vertex.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from shadowmatch.core.arrays import I64
from shadowmatch.core.errors import ModelError
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import (
    RawBuilding,
    RawFile,
    crs_height_datum,
    is_geographic,
    normalise_crs,
)

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["MESH_SUFFIXES", "READERS", "MeshReader", "read_mesh"]

GROUND_MAX_EXTENT_M = 0.5


def _components(faces: I64, n_vertices: int) -> list[I64]:
    """Face index arrays of the connected components (faces sharing a vertex), largest id order."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    if len(faces) == 0:
        return []
    # vertex graph: edges along every face
    a = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    b = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    g = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n_vertices, n_vertices))
    _n, labels = connected_components(g, directed=False)
    face_label = labels[faces[:, 0]]
    order = np.argsort(face_label, kind="stable")
    sl = face_label[order]
    cuts = np.flatnonzero(np.diff(sl)) + 1
    return [np.sort(c) for c in np.split(order, cuts)]


def read_mesh(
    path: Path, *, crs: str | None = None, mesh_origin: tuple[float, float, float] | None = None, up: str = "z"
) -> RawFile:
    """Load a mesh file with trimesh and split it into buildings (connected components)."""
    try:
        import trimesh
    except ImportError:
        raise ModelError(f"{path}: reading meshes needs trimesh (pip install trimesh)") from None
    if crs is None:
        raise ModelError(
            f"{path}: a mesh file has no CRS; pass its CRS and the origin of its coordinates "
            "(--crs EPSG:28992 --mesh-origin X,Y,Z; or --crs EPSG:4326 --mesh-origin LON,LAT,H for a mesh in "
            "metres east/north/up about that point)"
        )
    use = normalise_crs(crs, path=path, what="--crs")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:
        raise ModelError(f"{path}: trimesh cannot read this mesh: {type(exc).__name__}: {exc}") from None
    if isinstance(loaded, list | tuple):
        loaded = trimesh.util.concatenate(loaded)
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    f = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(v) == 0 or len(f) == 0:
        raise ModelError(f"{path}: the mesh has no triangles ({len(v)} vertices, {len(f)} faces)")
    if f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= len(v):
        raise ModelError(f"{path}: faces are not triangles indexing the {len(v)} vertices")
    if up == "y":
        v = np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])
    o = np.zeros(3) if mesh_origin is None else np.asarray(mesh_origin, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(o)):
        raise ModelError(f"{path}: mesh origin {mesh_origin!r} must be three finite numbers")
    if is_geographic(use):
        if mesh_origin is None:
            raise ModelError(f"{path}: with a geographic CRS ({use}) the mesh origin (lon, lat, h) is required")
        bad = ~np.all(np.isfinite(v), axis=1)
        vv = np.where(bad[:, None], 0.0, v)
        lat, lon, _h = enu_to_geodetic(vv[:, 0], vv[:, 1], 0.0, float(o[1]), float(o[0]), 0.0)
        xyz = np.column_stack([lon, lat, o[2] + v[:, 2]])
        xyz[bad] = np.nan
        crs_out = "EPSG:4326"
        datum = "unknown"
        note = f"{path.name}: heights = origin height + mesh z; datum as the origin's (stated by the user)"
    else:
        xyz = v + o
        crs_out = use
        datum, note = crs_height_datum(use)
    raw = RawFile(path=path, crs=crs_out, height_datum=datum)
    raw.notes.append(f"{path.name}: {note}")
    # drop triangles with non-finite vertices (counted), then weld vertices by position (1 µm) so that
    # files storing every face's vertices separately (OBJ with normals/UVs) still form components
    finite = np.all(np.isfinite(v), axis=1)
    bad_f = ~finite[f].all(axis=1)
    for _ in range(int(bad_f.sum())):
        raw.skip("NaN or infinite coordinate", f"{path.name} triangle")
    f = f[~bad_f]
    if len(f) == 0:
        raise ModelError(f"{path}: every triangle has a NaN or infinite vertex")
    key = np.where(finite[:, None], np.round(v, 6), 0.0)
    _uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.reshape(-1)
    f = inv[f]
    xyz = xyz[first]
    comps = _components(f, len(first))
    n_ground = 0
    for k, cf in enumerate(comps):
        faces = f[cf]
        used, finv = np.unique(faces, return_inverse=True)
        local = xyz[used]
        zr = local[:, 2]
        if np.all(np.isfinite(zr)) and float(zr.max() - zr.min()) < GROUND_MAX_EXTENT_M and len(comps) > 1:
            raw.ground_arrays.append(raw.add(local))
            n_ground += 1
            continue
        ai = raw.add(local)
        raw.buildings.append(
            RawBuilding(
                id=f"{path.stem}/{k}", kind="mesh", mesh_array=ai, mesh_faces=finv.reshape(-1, 3).astype(np.int64),
                attributes={"component": k, "n_faces": len(cf)},
            )
        )
    if n_ground:
        raw.notes.append(f"{path.name}: {n_ground} flat components (< {GROUND_MAX_EXTENT_M} m tall) used as ground")
    return raw


MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
"""File endings read as meshes (with trimesh)."""


class MeshReader(ModelReader):
    """Triangle meshes (OBJ, PLY, STL, OFF, glTF, GLB); they need ``crs`` and usually ``mesh_origin``."""

    name = "mesh"
    suffixes = MESH_SUFFIXES
    description = "OBJ/PLY/STL/OFF/glTF/GLB"

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_mesh(path, crs=options.crs, mesh_origin=options.mesh_origin, up=options.up)


READERS = (MeshReader(),)
"""What this module registers (:mod:`.registry`)."""
