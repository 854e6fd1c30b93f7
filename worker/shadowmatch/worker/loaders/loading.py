"""Load 3D city models into one :class:`~shadowmatch.worker.model.CityModel` (local ENU frame).

``load_model(paths, crs=…, origin=…, ground_h_m=…, dem=…, lod=…)`` detects each file's format from its
extension and content, reads every file (several files are merged into one model and one frame), and
converts all coordinates to local east/north [m] about one origin (default: the centre of the data's
lon/lat bounding box) with heights in the model's vertical datum. See ``docs/models.md``.

Formats (one module each): KML/KMZ (:mod:`.kml`), CityJSON 1.x/2.0 (:mod:`.cityjson`),
CityGML 1.0/2.0 (:mod:`.citygml`), GeoJSON/GeoPackage footprints (:mod:`.footprints`),
OBJ/PLY/STL/OFF/glTF/GLB meshes (:mod:`.mesh`).

Degenerate polygons (NaN, fewer than 3 distinct vertices, zero area) are skipped, counted in
``CityModel.skipped`` and reported in one warning per file; a file that cannot be read raises
:class:`~shadowmatch.core.errors.ModelError` naming the file, the feature and the problem.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.buildings import mesh_building, prism_building, surface_building
from shadowmatch.worker.loaders.common import (
    RawFile,
    drop_implausible_lonlat,
    file_to_local,
    file_to_lonlat,
    lonlat_bbox,
    parse_json,
)
from shadowmatch.worker.model import Building, CityModel, ConstantTerrain, Terrain
from shadowmatch.worker.plausible import MAX_HEIGHT_M, MIN_HEIGHT_M

__all__ = ["MESH_SUFFIXES", "detect_format", "load_model"]

log = logging.getLogger("shadowmatch.worker.loaders")


MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
_FORMATS = ("KML/KMZ, CityJSON (.json), CityGML (.gml/.xml), GeoJSON (.geojson), GeoPackage (.gpkg), FlatGeobuf (.fgb), "
            "GeoParquet (.parquet), vector tiles (a Z/X/Y.pbf folder, .mbtiles, .pmtiles), OBJ/PLY/STL/OFF/glTF/GLB")


def detect_format(path: Path) -> str:
    """'kml', 'cityjson', 'citygml', 'geojson', 'ogr' (GeoPackage, FlatGeobuf, shapefile), 'geoparquet',
    'mvt' (vector tiles: a tile folder, MBTiles, PMTiles, one Z/X/Y.pbf) or 'mesh'."""
    suf = path.suffix.lower()
    name = path.name.lower()
    if path.is_dir() or suf in (".mbtiles", ".pmtiles", ".pbf", ".mvt"):
        return "mvt"
    if suf in (".parquet", ".geoparquet"):
        return "geoparquet"
    if suf in (".kml", ".kmz"):
        return "kml"
    if suf in MESH_SUFFIXES:
        return "mesh"
    if suf in (".gpkg", ".shp", ".fgb"):
        return "ogr"
    if suf in (".gml", ".citygml"):
        return "citygml"
    if suf == ".geojson":
        return "geojson"
    if name.endswith((".city.json", ".cityjson")):
        return "cityjson"
    # sniff the content
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError as exc:
        raise ModelError(f"{path}: cannot read: {exc}") from None
    text = head.lstrip(b"\xef\xbb\xbf \t\r\n")
    if text.startswith(b"{"):
        if b'"CityJSON"' in head:
            return "cityjson"
        if b'"FeatureCollection"' in head or b'"Feature"' in head:
            return "geojson"
        return "json"  # decided after parsing
    if text.startswith(b"<"):
        low = head.lower()
        if b"<kml" in low:
            return "kml"
        if b"citygml" in low or b"citymodel" in low:
            return "citygml"
        return "citygml"
    if head[:2] == b"PK":
        return "kml"  # KMZ without its extension
    raise ModelError(f"{path}: unknown model format (extension {suf or 'none'}); valid: {_FORMATS}")


def _read_one(path: Path, opts: dict[str, Any]) -> list[RawFile]:
    if not path.exists():
        raise ModelError(f"{path}: model file does not exist")
    if path.is_dir():
        from shadowmatch.worker.loaders.vectortiles import is_tile_folder

        if not is_tile_folder(path):
            raise ModelError(f"{path}: is a directory but not a vector-tile folder (Z/X/Y.pbf); pass the model "
                             "files themselves")
    fmt = detect_format(path)
    if fmt == "json":
        fmt = _json_format(path)
    if fmt == "kml":
        from shadowmatch.worker.loaders.kml import read_kml

        return [read_kml(path)]
    if fmt == "cityjson":
        from shadowmatch.worker.loaders.cityjson import read_cityjson

        return [read_cityjson(path, crs=opts["crs"], lod=opts["lod"], types=opts["types"])]
    if fmt == "citygml":
        from shadowmatch.worker.loaders.citygml import read_citygml

        return [read_citygml(path, crs=opts["crs"], lod=opts["lod"])]
    if fmt == "mvt":
        from shadowmatch.worker.loaders.vectortiles import read_vector_tiles

        return [read_vector_tiles(path, layer=opts["layer"], zoom=opts["zoom"], storey_h_m=opts["storey_h_m"])]
    if fmt == "geoparquet":
        from shadowmatch.worker.loaders.geoparquet import read_geoparquet

        return [read_geoparquet(path, crs=opts["crs"], storey_h_m=opts["storey_h_m"])]
    if fmt in ("geojson", "ogr"):
        from shadowmatch.worker.loaders.footprints import read_footprints

        return [read_footprints(path, crs=opts["crs"], storey_h_m=opts["storey_h_m"])]
    from shadowmatch.worker.loaders.mesh import read_mesh

    return [read_mesh(path, crs=opts["crs"], mesh_origin=opts["mesh_origin"], up=opts["up"])]


def _json_format(path: Path) -> str:
    """'cityjson' or 'geojson' for a JSON file whose first bytes did not say: by its top-level type."""
    doc = parse_json(path, path.read_bytes())
    t = doc.get("type") if isinstance(doc, dict) else None
    if t in ("CityJSON", "CityJSONFeature"):
        return "cityjson"
    if t in ("FeatureCollection", "Feature"):
        return "geojson"
    raise ModelError(f"{path}: JSON of type {t!r}: neither CityJSON nor GeoJSON (valid: {_FORMATS})")


def _merge_datum(files: list[RawFile]) -> str:
    """The model's height datum from its files': one known datum ('msl', 'ellipsoidal'), else 'unknown'
    when a file's datum is unknown, else 'ground' (every file gives heights above the ground: footprints,
    vector tiles). Files of different known datums cannot be merged."""
    known = {f.height_datum for f in files if f.height_datum not in ("unknown", "ground")}
    if len(known) > 1:
        names = ", ".join(f"{f.path.name}: {f.height_datum}" for f in files)
        raise ModelError(
            f"model files use different height datums ({names}); convert them to one datum first "
            "(mixing MSL and ellipsoidal heights shifts buildings by tens of metres)"
        )
    if known:
        d = known.pop()
        if any(f.height_datum == "unknown" for f in files):
            log.warning("some model files declare no height datum; assuming %s like the others", d)
        return d
    if files and all(f.height_datum == "ground" for f in files):
        return "ground"
    return "unknown"


def load_model(
    paths: Sequence[str | Path] | str | Path,
    *,
    crs: str | None = None,
    origin: tuple[float, float] | None = None,
    ground_h_m: float | None = None,
    dem: str | Path | None = None,
    lod: str | None = None,
    dem_crs: str | None = None,
    mesh_origin: tuple[float, float, float] | None = None,
    up: str = "z",
    storey_h_m: float = 3.0,
    types: Sequence[str] = ("Building", "BuildingPart"),
    layer: str | None = None,
    zoom: int | None = None,
    merge_coplanar: bool = True,
) -> CityModel:
    """Read and merge model files into one :class:`CityModel` in a local east/north/height frame.

    ``paths``: model files (format from extension/content). ``crs``: the CRS of files that declare
    none (CityJSON without ``referenceSystem``, GeoJSON, meshes), and an override for those that do
    (a warning when they differ); KML is always WGS84. ``origin``: (lat_deg, lon_deg) of the frame
    (default: centre of the lon/lat bounding box of all data). ``ground_h_m``: a constant terrain
    height [m, model datum] (overrides ground points of the model). ``dem``: a DEM raster (.asc, or
    what rasterio reads), CRS ``dem_crs`` or its own. ``lod``: CityJSON/CityGML level of detail to use
    per object: None = the highest available; '1', '1.2', '2', … = the highest available not above
    it (objects without one fall back to their lowest LoD, counted in the notes). ``mesh_origin``:
    (x, y, z) in ``crs`` of a mesh's local coordinates (a geographic ``crs`` means the mesh is in
    metres east/north/up about (lon, lat, h) = ``mesh_origin``); ``up``: 'z' or 'y' (y-up glTF).
    ``storey_h_m``: height per ``building:levels`` of footprints [m]. ``types``: CityJSON object types
    read as buildings. ``layer``: the building layer of vector tiles (default: the first of
    ``building``, ``buildings``, ``bldg``); ``zoom``: the zoom of vector tiles to read (default: the highest).
    ``merge_coplanar``: unite touching footprints of one base and roof height (vector tiles, GeoParquet,
    FlatGeobuf, GeoPackage, GeoJSON; exact: no skymask bin changes).
    """
    t0 = time.perf_counter()
    if isinstance(paths, str | Path):
        paths = [paths]
    plist = [Path(p) for p in paths]
    if not plist:
        raise ModelError("no model files given (valid: one or more of " + _FORMATS + ")")
    if up not in ("z", "y"):
        raise ModelError(f"up axis {up!r} is not valid (valid: 'z' or 'y')")
    if not (storey_h_m > 0):
        raise ModelError(f"storey height {storey_h_m!r} m must be positive")
    opts = {"crs": crs, "lod": lod, "types": tuple(types), "storey_h_m": storey_h_m, "mesh_origin": mesh_origin, "up": up,
            "layer": layer, "zoom": zoom}
    files: list[RawFile] = []
    for p in plist:
        files.extend(_read_one(p, opts))
    lat0, lon0 = _to_local(files, plist, origin)
    datum = _merge_datum(files)
    ground: list[F64] = []
    built = _buildings_with_heights(files, ground)
    terrain, notes = _terrain(files, ground, lat0, lon0, ground_h_m=ground_h_m, dem=dem, dem_crs=dem_crs)
    if datum == "ground" and (dem is not None or ground_h_m is not None):
        datum = "unknown"  # heights above a DEM or a given ground height: that terrain's datum, not declared
    buildings, skipped = _place_and_merge(files, built, terrain, notes, merge_coplanar)
    if not buildings:
        detail = "; ".join(f"{n} × {p}" for p, n in sorted(skipped.items())) or "no building geometry found"
        raise ModelError(f"{', '.join(str(p) for p in plist)}: no usable buildings ({detail})")
    crs_list = list(dict.fromkeys(raw.crs for raw in files))
    model = CityModel(
        origin_lat_deg=lat0,
        origin_lon_deg=lon0,
        buildings=buildings,
        terrain=terrain,
        height_datum=datum,
        crs=",".join(crs_list),
        sources=[str(p) for p in plist],
        skipped=dict(skipped),
        notes=notes,
    )
    log.info(
        "loaded %d buildings (%d prisms, %d meshes) from %d file(s) in %.2f s; origin %.6f, %.6f; heights %s",
        len(buildings), sum(b.is_prism for b in buildings), sum(not b.is_prism for b in buildings), len(plist),
        time.perf_counter() - t0, lat0, lon0, datum,
    )
    return model


def _to_local(files: list[RawFile], plist: list[Path], origin: tuple[float, float] | None) -> tuple[float, float]:
    """Convert every file's coordinates to the local frame, in place; returns the frame's origin (lat, lon)
    [deg]: ``origin``, or the centre of the lon/lat bounding box of all the data."""
    for raw in files:
        file_to_lonlat(raw)
        drop_implausible_lonlat(raw)
    if origin is None:
        bb = lonlat_bbox(files)
        skipped = Counter[str]()
        for raw in files:
            skipped.update(raw.skipped)
        if bb is None and skipped:
            detail = "; ".join(f"{n} × {p}" for p, n in sorted(skipped.items()))
            raise ModelError(f"{', '.join(str(p) for p in plist)}: no usable buildings ({detail})")
        if bb is None:
            raise ModelError(
                "no coordinates in " + ", ".join(str(p) for p in plist) + " (no buildings with finite vertices)"
            )
        lat0, lon0 = 0.5 * (bb[1] + bb[3]), 0.5 * (bb[0] + bb[2])
    else:
        lat0, lon0 = float(origin[0]), float(origin[1])
        if not (np.isfinite(lat0) and np.isfinite(lon0) and abs(lat0) <= 90 and -180 <= lon0 <= 360):
            raise ModelError(f"origin {origin!r} is not a valid (lat_deg, lon_deg)")
    for raw in files:
        file_to_local(raw, lat0, lon0)
    return lat0, lon0


def _buildings_with_heights(files: list[RawFile], ground: list[F64]) -> list[list[Building | None]]:
    """Per file and raw building: the buildings that carry their own heights (surfaces, meshes; None for
    the others, prisms, which stand on the terrain). Appends the ground points the model carries to
    ``ground`` (building bases, ground surfaces, terrain objects)."""
    built: list[list[Building | None]] = []
    for raw in files:
        out: list[Building | None] = []
        for rb in raw.buildings:
            if rb.kind == "surfaces":
                out.append(surface_building(raw, rb, ground))
            elif rb.kind == "mesh":
                out.append(mesh_building(raw, rb, ground))
            else:
                out.append(None)
        for gi in raw.ground_arrays:
            ground.append(raw.arrays[gi])
        built.append(out)
    return built


def _terrain(
    files: list[RawFile],
    ground: list[F64],
    lat0: float,
    lon0: float,
    *,
    ground_h_m: float | None,
    dem: str | Path | None,
    dem_crs: str | None,
) -> tuple[Terrain, list[str]]:
    """The terrain, in the order of preference of :mod:`shadowmatch.worker.terrain` (a DEM, a constant,
    the model's ground points, flat 0 m), and the notes saying which."""
    notes: list[str] = []
    terrain: Terrain
    if dem is not None:
        from shadowmatch.worker.terrain import read_dem

        terrain = read_dem(dem, dem_crs).with_origin(lat0, lon0)
        notes.append(f"terrain: DEM {dem}")
    elif ground_h_m is not None:
        if not np.isfinite(ground_h_m):
            raise ModelError(f"ground height {ground_h_m!r} m must be a finite number")
        if not MIN_HEIGHT_M <= ground_h_m <= MAX_HEIGHT_M:
            raise ModelError(
                f"ground height {ground_h_m!r} m is outside {MIN_HEIGHT_M:.0f} to {MAX_HEIGHT_M:.0f} m (a typo?)"
            )
        terrain = ConstantTerrain(float(ground_h_m))
        notes.append(f"terrain: constant {float(ground_h_m):g} m")
    else:
        pts = [g for g in ground if len(g)]
        if pts:
            from shadowmatch.worker.terrain import PointTerrain

            allg = np.concatenate(pts, axis=0)
            allg = allg[np.all(np.isfinite(allg), axis=1)]
            n_all = len(allg)
            allg = allg[(allg[:, 2] >= MIN_HEIGHT_M) & (allg[:, 2] <= MAX_HEIGHT_M)]
            if len(allg) < n_all:
                notes.append(f"terrain: {n_all - len(allg)} ground points with implausible heights ignored")
            terrain = PointTerrain(allg) if len(allg) else ConstantTerrain(0.0)
            notes.append(f"terrain: TIN over {len(allg)} ground points of the model")
        else:
            terrain = ConstantTerrain(0.0)
            if any(rb.kind == "prism" for raw in files for rb in raw.buildings) or any(
                    raw.prisms is not None and len(raw.prisms) for raw in files):
                msg = (
                    "terrain: the model carries no ground heights; building bases and the grid use a flat "
                    "ground at 0 m of the model datum (pass ground_h_m / --ground-h-m or a DEM to change it)"
                )
                log.info(msg)
                notes.append(msg)
    return terrain, notes


def _place_and_merge(
    files: list[RawFile], built: list[list[Building | None]], terrain: Terrain, notes: list[str], merge: bool = True
) -> tuple[list[Building], Counter[str]]:
    """Every file's buildings in one list: prisms placed on the terrain, ids made unique across files, the
    skipped features counted and reported per file. Appends the files' notes to ``notes``."""
    buildings: list[Building] = []
    skipped: Counter[str] = Counter()
    seen: set[str] = set()
    multi = len(files) > 1
    for raw, file_built in zip(files, built, strict=True):
        for rb, b in zip(raw.buildings, file_built, strict=True):
            if rb.kind == "prism":
                b = prism_building(raw, rb, terrain)
            if b is None:
                continue
            b.attributes.setdefault("source", raw.path.name)
            b.id = _unique_id(b.id, raw, seen, multi)
            seen.add(b.id)
            buildings.append(b)
        if raw.prisms is not None:
            from shadowmatch.worker.loaders.prisms import table_buildings

            for b in table_buildings(raw, terrain, merge=merge):
                b.attributes["source"] = raw.path.name
                b.id = _unique_id(b.id, raw, seen, multi)
                seen.add(b.id)
                buildings.append(b)
        if raw.skipped:
            detail = "; ".join(
                f"{n} × {prob} (first: {raw.examples.get(prob, '?')})" for prob, n in sorted(raw.skipped.items())
            )
            log.warning("%s: skipped %d degenerate polygons/features: %s", raw.path, sum(raw.skipped.values()), detail)
            skipped.update(raw.skipped)
        if raw.ignored:
            log.info("%s: ignored non-building objects: %s", raw.path.name, dict(raw.ignored))
        notes.extend(raw.notes)
    return buildings, skipped


def _unique_id(bid: str, raw: RawFile, seen: set[str], multi: bool) -> str:
    """``bid``, or when it is taken: prefixed with the file's stem (several files) or suffixed ``#dup``,
    then numbered until it is free."""
    if bid not in seen:
        return bid
    bid = f"{raw.path.stem}:{bid}" if multi else f"{bid}#dup"
    k = 2
    base_id = bid
    while bid in seen:
        bid = f"{base_id}{k}"
        k += 1
    return bid
