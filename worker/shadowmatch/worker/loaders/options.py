"""The options of model loading, in one object: :class:`ModelOptions`."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from shadowmatch.core.errors import ModelError

__all__ = ["ModelOptions"]


@dataclass(frozen=True)
class ModelOptions:
    """How to read model files and place them in the local frame. Every field has a default that suits files
    which declare their CRS and heights; the readers use the fields that concern their format.

    ``format``: the reader to use for every file (a name in ``READERS``; default None: detected per file from
    its name and content). ``crs``: the CRS of files that declare none (CityJSON without ``referenceSystem``,
    GeoJSON, meshes), and an override for those that do (a warning when they differ); KML is always WGS84.
    ``origin``: (lat_deg, lon_deg) of the frame (default: the centre of the lon/lat bounding box of all data).
    ``ground_h_m``: a constant terrain height [m, model datum] (overrides ground points of the model).
    ``dem``: a DEM raster (.asc, or what rasterio reads), CRS ``dem_crs`` or its own. ``lod``: CityJSON/CityGML
    level of detail to use per object: None = the highest available; '1', '1.2', '2', … = the highest
    available not above it (objects without one fall back to their lowest LoD, counted in the notes).
    ``mesh_origin``: (x, y, z) in ``crs`` of a mesh's local coordinates (a geographic ``crs`` means the mesh is
    in metres east/north/up about (lon, lat, h) = ``mesh_origin``); ``up``: 'z' or 'y' (y-up glTF).
    ``storey_h_m``: height per ``building:levels`` of footprints [m]. ``types``: CityJSON object types read as
    buildings. ``layer``: the building layer of vector tiles (default: the first of ``building``,
    ``buildings``, ``bldg``); ``zoom``: the zoom of vector tiles to read (default: the highest).
    ``merge_coplanar``: unite touching footprints of one base and roof height (vector tiles, GeoParquet,
    FlatGeobuf, GeoPackage, GeoJSON; exact: no skymask bin changes).

    Raises :class:`~shadowmatch.core.errors.ModelError` for a value that cannot be right (an unknown up axis,
    a storey height that is not positive).
    """

    format: str | None = None
    crs: str | None = None
    origin: tuple[float, float] | None = None
    ground_h_m: float | None = None
    dem: str | Path | None = None
    dem_crs: str | None = None
    lod: str | None = None
    mesh_origin: tuple[float, float, float] | None = None
    up: str = "z"
    storey_h_m: float = 3.0
    types: tuple[str, ...] = ("Building", "BuildingPart")
    layer: str | None = None
    zoom: int | None = None
    merge_coplanar: bool = True

    def __post_init__(self) -> None:
        if self.up not in ("z", "y"):
            raise ModelError(f"up axis {self.up!r} is not valid (valid: 'z' or 'y')")
        if not (self.storey_h_m > 0):
            raise ModelError(f"storey height {self.storey_h_m!r} m must be positive")
        if not isinstance(self.types, tuple):
            object.__setattr__(self, "types", tuple(self.types))

    def updated(self, **changes: Any) -> ModelOptions:
        """A copy with ``changes`` (field names) applied; an unknown name raises ``TypeError`` naming the valid ones."""
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            valid = ", ".join(f.name for f in fields(self))
            raise TypeError(f"unknown model option(s) {', '.join(sorted(unknown))} (valid: {valid})")
        return replace(self, **changes) if changes else self
