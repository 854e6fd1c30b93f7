"""Load 3D city models into one :class:`~shadowmatch.worker.model.CityModel` (local ENU frame).

``load_model(paths, crs=…, origin=…, ground_h_m=…, dem=…, lod=…)`` detects each file's format from its
extension and content, reads every file (several files are merged into one model and one frame), and
converts all coordinates to local east/north [m] about one origin (default: the centre of the data's
lon/lat bounding box) with heights in the model's vertical datum. See ``docs/models.md``.

Formats (one module each): KML/KMZ (:mod:`.loader_kml`), CityJSON 1.x/2.0 (:mod:`.loader_cityjson`),
CityGML 1.0/2.0 (:mod:`.loader_citygml`), GeoJSON/GeoPackage footprints (:mod:`.loader_footprints`),
OBJ/PLY/STL/OFF/glTF/GLB meshes (:mod:`.loader_mesh`).

Degenerate polygons (NaN, fewer than 3 distinct vertices, zero area) are skipped, counted in
``CityModel.skipped`` and reported in one warning per file; a file that cannot be read raises
:class:`~shadowmatch.core.errors.ModelError` naming the file, the feature and the problem.
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loader_common import (
    RawBuilding,
    RawFile,
    drop_closing,
    file_to_local,
    file_to_lonlat,
    lonlat_bbox,
    newell_normal,
    polygon2d,
    ring_problem,
)
from shadowmatch.worker.model import Building, CityModel, ConstantTerrain, Terrain

__all__ = ["MESH_SUFFIXES", "detect_format", "load_model", "triangulate_polygon"]

log = logging.getLogger("shadowmatch.worker.loaders")


MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
_FORMATS = "KML/KMZ, CityJSON (.json), CityGML (.gml/.xml), GeoJSON (.geojson), GeoPackage (.gpkg), OBJ/PLY/STL/OFF/glTF/GLB"


def detect_format(path: Path) -> str:
    """'kml', 'cityjson', 'citygml', 'geojson', 'ogr' (GeoPackage, shapefile) or 'mesh'."""
    suf = path.suffix.lower()
    name = path.name.lower()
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
        raise ModelError(f"{path}: is a directory; pass the model files themselves")
    fmt = detect_format(path)
    if fmt == "json":
        try:
            doc = json.loads(path.read_bytes())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ModelError(f"{path}: not valid JSON: {exc}") from None
        t = doc.get("type") if isinstance(doc, dict) else None
        if t in ("CityJSON", "CityJSONFeature"):
            fmt = "cityjson"
        elif t in ("FeatureCollection", "Feature"):
            fmt = "geojson"
        else:
            raise ModelError(f"{path}: JSON of type {t!r}: neither CityJSON nor GeoJSON (valid: {_FORMATS})")
    if fmt == "kml":
        from shadowmatch.worker.loader_kml import read_kml

        return [read_kml(path)]
    if fmt == "cityjson":
        from shadowmatch.worker.loader_cityjson import read_cityjson

        return [read_cityjson(path, crs=opts["crs"], lod=opts["lod"], types=opts["types"])]
    if fmt == "citygml":
        from shadowmatch.worker.loader_citygml import read_citygml

        return [read_citygml(path, crs=opts["crs"], lod=opts["lod"])]
    if fmt in ("geojson", "ogr"):
        from shadowmatch.worker.loader_footprints import read_footprints

        return [read_footprints(path, crs=opts["crs"], storey_h_m=opts["storey_h_m"])]
    from shadowmatch.worker.loader_mesh import read_mesh

    return [read_mesh(path, crs=opts["crs"], mesh_origin=opts["mesh_origin"], up=opts["up"])]


# --------------------------------------------------------------------------------------------------
# geometry after conversion (local metres)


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


def _surface_building(raw: RawFile, rb: RawBuilding, ground_out: list[F64]) -> Building | None:
    import shapely

    feature = f"{rb.id!r}"
    polys: list[tuple[list[F64], str | None, F64]] = []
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
    if not polys:
        raw.skip("building without a valid surface", feature)
        return None
    allv = np.concatenate([r for rings, _, _ in polys for r in rings], axis=0)
    zmin, zmax = float(allv[:, 2].min()), float(allv[:, 2].max())
    ground_polys = [rings for rings, sem, _ in polys if sem == "GroundSurface"]
    for rings in ground_polys:
        ground_out.append(rings[0])
    if not ground_polys:  # the building's base ring(s) as terrain samples
        low = allv[np.abs(allv[:, 2] - zmin) < 0.05]
        ground_out.append(low)
    attrs = dict(rb.attributes)
    # LoD1 prism?
    if rb.try_prism and zmax - zmin > 0.01:
        prism = True
        tops: list[Any] = []
        for rings, _, unit in polys:
            nz = abs(float(unit[2]))
            z = rings[0][:, 2]
            if nz > 0.999:
                if np.ptp(z) > 0.05:
                    prism = False
                    break
                if abs(float(z.mean()) - zmax) < 0.05:
                    p = polygon2d(rings)
                    if p is not None:
                        tops.append(p)
                elif abs(float(z.mean()) - zmin) >= 0.05:
                    prism = False
                    break
            elif nz > 0.02:
                prism = False
                break
        if prism and tops:
            fp = tops[0] if len(tops) == 1 else shapely.union_all(tops, grid_size=1e-3)
            if not fp.is_empty and fp.area > 1e-6:
                return Building(id=rb.id, footprint=fp, base_h_m=zmin, roof_h_m=zmax, attributes=attrs)
    # mesh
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
        raw.skip("building without a valid surface", feature)
        return None
    v = np.concatenate(verts, axis=0)
    f = np.concatenate(faces, axis=0)
    fp = None
    if ground_polys:
        gp = [p for p in (polygon2d(r) for r in ground_polys) if p is not None]
        if gp:
            fp = shapely.union_all(gp, grid_size=1e-3)
            if fp.is_empty:
                fp = None
    if fp is None:
        fp = _footprint_from_triangles(v, f)
    if fp is None:
        raw.skip("zero footprint area (vertical surfaces only)", feature)
        return None
    return Building(
        id=rb.id, footprint=fp, base_h_m=zmin, roof_h_m=None, mesh_vertices_m=v, mesh_faces=f, attributes=attrs
    )


def _mesh_building(raw: RawFile, rb: RawBuilding, ground_out: list[F64]) -> Building | None:
    assert rb.mesh_array is not None and rb.mesh_faces is not None
    v = raw.arrays[rb.mesh_array]
    feature = f"{rb.id!r}"
    if not np.all(np.isfinite(v)):
        raw.skip("NaN or infinite coordinate", feature)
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


def _prism_building(raw: RawFile, rb: RawBuilding, terrain: Terrain) -> Building | None:
    import shapely

    feature = f"{rb.id!r}"
    polys = []
    for idx in rb.footprints:
        rings = _clean_rings(raw, idx, feature)
        if rings is None:
            continue
        p = polygon2d(rings)
        if p is None:
            raw.skip("zero area", feature)
            continue
        if not shapely.Polygon(rings[0][:, :2]).is_valid:
            raw.notes.append(f"{raw.path.name}: {feature}: self-intersecting footprint repaired (make_valid)")
        polys.append(p)
    if not polys:
        return None
    fp = polys[0] if len(polys) == 1 else shapely.union_all(polys, grid_size=1e-3)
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
    if not (np.isfinite(roof) and np.isfinite(base)):
        raw.skip("NaN or infinite coordinate", feature)
        return None
    if roof <= base + 1e-3:
        raw.skip("roof not above its base", feature)
        return None
    return Building(id=rb.id, footprint=fp, base_h_m=float(base), roof_h_m=float(roof), attributes=dict(rb.attributes))


# --------------------------------------------------------------------------------------------------


def _merge_datum(files: list[RawFile]) -> str:
    known = {f.height_datum for f in files if f.height_datum != "unknown"}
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
    read as buildings.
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
    opts = {"crs": crs, "lod": lod, "types": tuple(types), "storey_h_m": storey_h_m, "mesh_origin": mesh_origin, "up": up}
    files: list[RawFile] = []
    for p in plist:
        files.extend(_read_one(p, opts))
    for raw in files:
        file_to_lonlat(raw)
    if origin is None:
        bb = lonlat_bbox(files)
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
    datum = _merge_datum(files)

    # 1. buildings that carry their own heights (surfaces, meshes) and the ground points
    ground: list[F64] = []
    built: dict[int, list[Building | None]] = {}
    for fi, raw in enumerate(files):
        out: list[Building | None] = []
        for rb in raw.buildings:
            if rb.kind == "surfaces":
                out.append(_surface_building(raw, rb, ground))
            elif rb.kind == "mesh":
                out.append(_mesh_building(raw, rb, ground))
            else:
                out.append(None)
        for gi in raw.ground_arrays:
            ground.append(raw.arrays[gi])
        built[fi] = out

    # 2. terrain
    notes: list[str] = []
    terrain: Terrain
    if dem is not None:
        from shadowmatch.worker.terrain import read_dem

        terrain = read_dem(dem, dem_crs).with_origin(lat0, lon0)
        notes.append(f"terrain: DEM {dem}")
    elif ground_h_m is not None:
        if not np.isfinite(ground_h_m):
            raise ModelError(f"ground height {ground_h_m!r} m must be a finite number")
        terrain = ConstantTerrain(float(ground_h_m))
        notes.append(f"terrain: constant {float(ground_h_m):g} m")
    else:
        pts = [g for g in ground if len(g)]
        if pts:
            from shadowmatch.worker.terrain import PointTerrain

            allg = np.concatenate(pts, axis=0)
            allg = allg[np.all(np.isfinite(allg), axis=1)]
            terrain = PointTerrain(allg) if len(allg) else ConstantTerrain(0.0)
            notes.append(f"terrain: TIN over {len(allg)} ground points of the model")
        else:
            terrain = ConstantTerrain(0.0)
            if any(rb.kind == "prism" for raw in files for rb in raw.buildings):
                msg = (
                    "terrain: the model carries no ground heights; building bases and the grid use a flat "
                    "ground at 0 m of the model datum (pass ground_h_m / --ground-h-m or a DEM to change it)"
                )
                log.info(msg)
                notes.append(msg)

    # 3. prisms on the terrain, merge
    buildings: list[Building] = []
    skipped: Counter[str] = Counter()
    seen: set[str] = set()
    multi = len(files) > 1
    for fi, raw in enumerate(files):
        for rb, b in zip(raw.buildings, built[fi], strict=True):
            if rb.kind == "prism":
                b = _prism_building(raw, rb, terrain)
            if b is None:
                continue
            b.attributes.setdefault("source", raw.path.name)
            if b.id in seen:
                b.id = f"{raw.path.stem}:{b.id}" if multi else f"{b.id}#dup"
                k = 2
                base_id = b.id
                while b.id in seen:
                    b.id = f"{base_id}{k}"
                    k += 1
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
