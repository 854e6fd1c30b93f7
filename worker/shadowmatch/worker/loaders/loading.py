"""Load 3D city models into one :class:`~shadowmatch.worker.model.CityModel` (local ENU frame).

``load_model(paths, options)`` (or ``load_model(paths, crs=…, lod=…, …)``, the fields of
:class:`~.options.ModelOptions`) picks each file's reader from :data:`~.registry.READERS` (by its name and
content, or ``options.format``), reads every file into a raw, source-CRS form (several files are merged into
one model and one frame), and converts all coordinates to local east/north [m] about one origin (default: the
centre of the data's lon/lat bounding box) with heights in the model's vertical datum. See ``docs/models.md``.

Shared steps after the readers: :mod:`.common` (the raw form, CRS names and datums, the local frame),
:mod:`.buildings` (raw buildings → :class:`~shadowmatch.worker.model.Building`) and :mod:`.prisms` (the
vectorised footprint table).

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
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.base import detect_format as _detect
from shadowmatch.worker.loaders.buildings import mesh_building, prism_building, surface_building
from shadowmatch.worker.loaders.common import (
    RawFile,
    drop_implausible_lonlat,
    file_to_local,
    file_to_lonlat,
    lonlat_bbox,
)
from shadowmatch.worker.loaders.options import ModelOptions
from shadowmatch.worker.loaders.prisms import table_buildings
from shadowmatch.worker.loaders.registry import FORMATS, READERS
from shadowmatch.worker.model import Building, CityModel, ConstantTerrain, Terrain
from shadowmatch.worker.plausible import MAX_HEIGHT_M, MIN_HEIGHT_M

__all__ = ["detect_format", "load_model", "reader_for"]

log = logging.getLogger("shadowmatch.worker.loaders")


def detect_format(path: Path) -> str:
    """The name of the reader (a key of :data:`~.registry.READERS`) of ``path``: 'kml', 'cityjson', 'citygml',
    'geojson', 'ogr' (GeoPackage, FlatGeobuf, shapefile), 'geoparquet', 'mvt' (vector tiles: a tile folder,
    MBTiles, PMTiles, one Z/X/Y.pbf) or 'mesh', from a folder a reader takes, the file name, the first bytes
    or (JSON) the parsed document."""
    return _detect(path, READERS, FORMATS)


def reader_for(name: str) -> ModelReader:
    """The reader registered as ``name``; :class:`ModelError` naming the valid ones otherwise."""
    try:
        return READERS[name]
    except KeyError:
        raise ModelError(f"unknown model format {name!r} (valid: {', '.join(READERS)})") from None


def _read_one(path: Path, opts: ModelOptions) -> RawFile:
    if not path.exists():
        raise ModelError(f"{path}: model file does not exist")
    reader = reader_for(opts.format) if opts.format is not None else READERS[detect_format(path)]
    return reader.read(path, opts)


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
    paths: Sequence[str | Path] | str | Path, options: ModelOptions | None = None, **changes: Any
) -> CityModel:
    """Read and merge model files into one :class:`CityModel` in a local east/north/height frame.

    ``paths``: model files (format from name/content, or ``options.format``). ``options``: how to read and
    place them (:class:`~.options.ModelOptions`, default: its defaults); ``changes``: fields of it to
    override, e.g. ``load_model(paths, crs="EPSG:28992", lod="1.2")``.
    """
    t0 = time.perf_counter()
    if isinstance(paths, str | Path):
        paths = [paths]
    plist = [Path(p) for p in paths]
    if not plist:
        raise ModelError("no model files given (valid: one or more of " + FORMATS + ")")
    opts = (options or ModelOptions()).updated(**changes)
    files = [_read_one(p, opts) for p in plist]
    lat0, lon0 = _to_local(files, plist, opts.origin)
    datum = _merge_datum(files)
    ground: list[F64] = []
    built = _buildings_with_heights(files, ground)
    terrain, notes = _terrain(files, ground, lat0, lon0, ground_h_m=opts.ground_h_m, dem=opts.dem, dem_crs=opts.dem_crs)
    if datum == "ground" and (opts.dem is not None or opts.ground_h_m is not None):
        datum = "unknown"  # heights above a DEM or a given ground height: that terrain's datum, not declared
    buildings, skipped = _place_and_merge(files, built, terrain, notes, opts.merge_coplanar)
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
