"""The worker's internal representation of a 3D city model, shared by every loader and kernel.

Every loader (KML, CityJSON, CityGML, footprints, meshes, the synthetic city) produces a
:class:`CityModel`: buildings in one local metric frame, east/north/up [m] about ``origin``
(a tangent plane, so azimuths in it are true-north), heights in the model's vertical datum
(``height_datum``: 'msl', 'ellipsoidal', 'ground' (heights above a local ground taken as flat
at 0 m: footprints and vector tiles without a terrain) or 'unknown'), plus the terrain.

A building is either an extruded footprint (LoD1 prism: ``roof_h_m`` set) or a general surface mesh
(LoD2 roofs, OBJ/PLY/glTF: ``mesh_vertices_m``/``mesh_faces`` set); every building has a 2D
footprint used for the indoor test.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.plausible import (
    MAX_BUILDING_HEIGHT_M,
    MAX_FOOTPRINT_WIDTH_M,
    MAX_HEIGHT_M,
    MIN_HEIGHT_M,
    SKIP_FOOTPRINT,
    footprint_width_m,
    height_problem,
)

__all__ = ["Building", "CityModel", "ConstantTerrain", "Terrain"]


class Terrain(Protocol):
    """Ground height [m, model datum] at local east/north positions [m]."""

    def height_at(self, east_m: F64, north_m: F64) -> F64: ...


@dataclass(frozen=True)
class ConstantTerrain:
    """Flat ground at ``h_m`` [m, model datum]."""

    h_m: float = 0.0

    def height_at(self, east_m: F64, north_m: F64) -> F64:
        return np.full(np.shape(east_m), self.h_m, dtype=np.float64)


@dataclass
class Building:
    """One building (or building part).

    ``footprint``: a shapely Polygon or MultiPolygon in the local frame [m].
    LoD1 prism: ``roof_h_m`` (absolute, model datum) and ``base_h_m``.
    Mesh: ``mesh_vertices_m`` (n, 3) float64 local east/north/up [m] and ``mesh_faces`` (m, 3) int64.
    Implausible geometry (:mod:`shadowmatch.worker.plausible`) raises :class:`ModelError`.
    """

    id: str
    footprint: Any
    base_h_m: float
    roof_h_m: float | None = None
    mesh_vertices_m: F64 | None = None
    mesh_faces: I64 | None = None
    attributes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        z = None if self.mesh_vertices_m is None else np.asarray(self.mesh_vertices_m)[:, 2]
        problem = height_problem(float(self.base_h_m), None if self.roof_h_m is None else float(self.roof_h_m), z)
        if problem is None and self.footprint is not None and footprint_width_m(self.footprint) > MAX_FOOTPRINT_WIDTH_M:
            problem = SKIP_FOOTPRINT
        if problem:
            raise ModelError(f"building {self.id!r}: {problem}")

    @classmethod
    def prisms(cls, ids: list[str], footprints: Any, base_h_m: F64, roof_h_m: F64, height_m: F64) -> list[Building]:
        """Many prisms at once, checked with array operations (the same bounds as one ``Building``'s):
        ``footprints`` (n,) shapely polygons [m], ``base_h_m``, ``roof_h_m`` (n,) absolute [m], ``height_m``
        (n,) the height above the ground each came with (kept in ``attributes['height_m']``)."""
        import shapely

        base = np.asarray(base_h_m, dtype=np.float64)
        roof = np.asarray(roof_h_m, dtype=np.float64)
        fps = np.asarray(footprints, dtype=object)
        hi = np.maximum(base, roof)
        with np.errstate(invalid="ignore"):
            fail = ~(np.isfinite(base) & np.isfinite(roof)) | (np.minimum(base, roof) < MIN_HEIGHT_M)
            fail |= (hi > MAX_HEIGHT_M) | (hi - base > MAX_BUILDING_HEIGHT_M)
        if len(fps):
            bb = shapely.bounds(fps)
            fail |= ~(np.maximum(bb[:, 2] - bb[:, 0], bb[:, 3] - bb[:, 1]) <= MAX_FOOTPRINT_WIDTH_M)
        if fail.any():  # the first one raises, with the message of the one-by-one check
            i = int(np.argmax(fail))
            cls(id=ids[i], footprint=fps[i], base_h_m=float(base[i]), roof_h_m=float(roof[i]))
        out = []
        for i, bid in enumerate(ids):  # the objects only: every check above is done on the arrays
            b_ = object.__new__(cls)
            b_.id, b_.footprint, b_.base_h_m, b_.roof_h_m = str(bid), fps[i], float(base[i]), float(roof[i])
            b_.mesh_vertices_m = None
            b_.mesh_faces = None
            b_.attributes = {"height_m": float(height_m[i])}
            out.append(b_)
        return out

    @property
    def is_prism(self) -> bool:
        return self.roof_h_m is not None and self.mesh_vertices_m is None


@dataclass
class CityModel:
    """Buildings and terrain in one local frame about ``origin_lat_deg``/``origin_lon_deg`` (height 0)."""

    origin_lat_deg: float
    origin_lon_deg: float
    buildings: list[Building]
    terrain: Terrain = field(default_factory=ConstantTerrain)
    height_datum: str = "unknown"
    crs: str = "EPSG:4326"
    sources: list[str] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)  # problem -> count, reported in a warning
    notes: list[str] = field(default_factory=list)  # how heights/terrain/CRS were interpreted (loaders)
