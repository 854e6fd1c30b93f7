"""Building footprints with heights: GeoJSON (stdlib json) and GeoPackage / FlatGeobuf / shapefile (pyogrio).

Each Polygon or MultiPolygon feature becomes one LoD1 prism standing on the terrain, through the vectorised
prism table of :mod:`shadowmatch.worker.loaders.prisms` (per feature only the parsing of its JSON values,
or none at all for the column-wise OGR formats):

* height above the ground [m] from the first property present of
  :data:`~shadowmatch.worker.loaders.prisms.HEIGHT_KEYS` (``height``, ``render_height``, ``measuredHeight``,
  ``building:height``, ``z``); else a storey count (``building:levels``, ``levels``, ``num_floors``) ×
  ``storey_h_m`` (default 3 m); values like ``"12 m"`` are read; a feature without any is skipped and counted;
* ``min_height`` (or ``render_min_height``, ``building:min_height``, ``base_height``) lifts the base above
  the ground (elevated parts, bridges between towers); ``building:min_level`` / ``min_floor`` × storey height
  likewise;
* roof = terrain under the footprint (mean over its outer vertices and an inner point) + height; base = terrain (minimum) +
  min_height; the height datum is that of the terrain (``ground_h_m`` / DEM), ``ground`` on the default flat one.
* CRS: GeoJSON (RFC 7946) is WGS84 lon/lat unless a legacy ``crs`` member names another; a GeoPackage or
  FlatGeobuf declares its own; ``crs=`` overrides either.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import RawFile, drop_closing, normalise_crs, parse_json
from shadowmatch.worker.loaders.geoparquet import table_from_columns
from shadowmatch.worker.loaders.prisms import (
    HEIGHT_KEYS,
    LEVEL_KEYS,
    MIN_HEIGHT_KEYS,
    MIN_LEVEL_KEYS,
    PrismTable,
    assemble_features,
    heights_from_columns,
)

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["READERS", "GeoJSONReader", "OGRReader", "read_footprints"]

def _features_geojson(path: Path) -> tuple[list[tuple[Any, dict[str, Any], str]], str | None]:
    doc = parse_json(path, path.read_bytes())
    if not isinstance(doc, dict):
        raise ModelError(f"{path}: not a GeoJSON object")
    crs_name = None
    c = doc.get("crs")
    if isinstance(c, dict) and isinstance(c.get("properties"), dict):
        crs_name = c["properties"].get("name")
    if doc.get("type") == "FeatureCollection":
        feats = doc.get("features")
        if not isinstance(feats, list):
            raise ModelError(f"{path}: FeatureCollection without a 'features' list")
    elif doc.get("type") == "Feature":
        feats = [doc]
    else:
        raise ModelError(f"{path}: GeoJSON type {doc.get('type')!r} (valid: FeatureCollection or Feature)")
    out = []
    for i, f in enumerate(feats):
        if not isinstance(f, dict):
            raise ModelError(f"{path}: feature #{i}: not a JSON object")
        fid = f.get("id")
        props = f.get("properties") or {}
        name = f"#{i}" + (f" (id {fid!r})" if fid is not None else "")
        out.append((f.get("geometry"), props if isinstance(props, dict) else {}, name))
    return out, crs_name


def _rings(raw: RawFile, coords: Any, feature: str) -> list[Any]:
    """The rings of one Polygon's coordinates as (k, 2) arrays (checked: a list of rings of positions)."""
    if not isinstance(coords, list) or not coords:
        raise raw.error(feature, "Polygon coordinates must be a list of rings ([[[x, y], …], …])")
    rings = []
    for ring in coords:
        try:
            a = np.asarray(ring, dtype=np.float64)
        except (TypeError, ValueError):
            raise raw.error(feature, "a ring is not a list of [x, y] or [x, y, z] numbers") from None
        if a.size == 0:
            a = np.zeros((0, 2))
        elif a.ndim != 2 or a.shape[1] not in (2, 3):
            raise raw.error(feature, f"a ring has shape {a.shape}, expected (k, 2) or (k, 3) positions")
        rings.append(a[:, :2])
    return rings


def _table_geojson(path: Path, raw: RawFile, storey_h_m: float) -> str | None:
    """The GeoJSON features as a prism table: per feature only the parsing of its JSON values; the
    polygons are made all at once (:func:`~shadowmatch.worker.loaders.prisms.assemble_features`)."""
    feats, declared = _features_geojson(path)
    ring_xy: list[Any] = []
    ring_poly: list[int] = []
    poly_feat: list[int] = []
    n_poly = 0
    rows: list[int] = []
    props_all: list[dict[str, Any]] = []
    names: list[str] = []
    ids: list[str] = []
    for geom, props, name in feats:
        feature = f"feature {name}"
        if not isinstance(geom, dict):
            raw.skip("feature without geometry", feature)
            continue
        gtype = geom.get("type")
        polys: Any
        if gtype == "Polygon":
            polys = [geom.get("coordinates")]
        elif gtype == "MultiPolygon":
            polys = geom.get("coordinates")
            if not isinstance(polys, list):
                raise raw.error(feature, "MultiPolygon coordinates must be a list of polygons")
        else:
            raw.skip(f"non-polygon geometry ({gtype})", feature)
            continue
        fi = len(rows)
        got = False
        for pc in polys:
            rings = _rings(raw, pc, feature)
            if len(drop_closing(rings[0])) < 3:
                continue
            for r in rings:
                if len(drop_closing(r)) >= 3:
                    ring_xy.append(r)
                    ring_poly.append(n_poly)
            poly_feat.append(fi)
            n_poly += 1
            got = True
        if not got:
            raw.skip("fewer than 3 distinct vertices", feature)
            continue
        rows.append(fi)
        props_all.append(props)
        names.append(feature)
        ids.append(str(props.get("id") or props.get("osm_id") or name.split(" ")[0]))
    n = len(rows)
    geoms = assemble_features(ring_xy, ring_poly, poly_feat, n)
    name_arr = np.array(names, dtype=object)
    keys = {k for p in props_all for k in p} & set(HEIGHT_KEYS + MIN_HEIGHT_KEYS + LEVEL_KEYS + MIN_LEVEL_KEYS)
    cols = {k: np.array([p.get(k) for p in props_all], dtype=object) for k in keys}
    roof, base = heights_from_columns(cols, n, storey_h_m, name_arr, raw)
    raw.prisms = PrismTable(geoms, roof, base, np.array(ids, dtype=object), name_arr)
    return str(declared) if declared else None


def _table_ogr(path: Path, raw: RawFile, storey_h_m: float) -> str | None:
    """GeoPackage / FlatGeobuf / shapefile features as a prism table, read column-wise with pyogrio (WKB
    decoded by one shapely call); returns the CRS the file declares."""
    try:
        import pyogrio.raw
        import shapely
    except ImportError:
        raise ModelError(
            f"{path}: reading GeoPackage/FlatGeobuf/shapefile footprints needs pyogrio (pip install pyogrio); "
            "or convert the file to GeoJSON, which needs nothing"
        ) from None
    try:
        meta, fids, geoms, fields = pyogrio.raw.read(path)
    except Exception as exc:
        raise ModelError(f"{path}: cannot read it with GDAL/pyogrio: {exc}") from None
    try:
        g = shapely.from_wkb(np.asarray(geoms, dtype=object), on_invalid="raise")
    except Exception as exc:
        raise ModelError(f"{path}: bad geometry: {exc}") from None
    names = list(meta.get("fields", []))
    cols = {n: fields[k] for k, n in enumerate(names)}
    ids = cols.get("id", cols.get("osm_id", fids if fids is not None else None))
    raw.prisms = table_from_columns(raw, g, cols, storey_h_m, ids=ids)
    crs = meta.get("crs")
    return str(crs) if crs else None


def read_footprints(path: Path, *, crs: str | None = None, storey_h_m: float = 3.0) -> RawFile:
    """Parse GeoJSON / GeoPackage / FlatGeobuf / shapefile footprints into prisms (heights above the
    terrain), as a prism table (:mod:`shadowmatch.worker.loaders.prisms`)."""
    ogr = path.suffix.lower() in (".gpkg", ".shp", ".fgb")
    raw = RawFile(path=path, crs="OGC:CRS84", height_datum="ground")
    if ogr:
        declared = _table_ogr(path, raw, storey_h_m)
        default = None
    else:
        declared = _table_geojson(path, raw, storey_h_m)
        default = "OGC:CRS84"
    if crs is not None:
        use = normalise_crs(crs, path=path, what="--crs")
    elif declared:
        use = normalise_crs(declared, path=path, what="CRS")
    elif default:
        use = default
    else:
        raise ModelError(f"{path}: the file declares no CRS; pass one with --crs / crs=, e.g. EPSG:28992")
    raw.crs = use
    raw.notes.append(
        f"{path.name}: footprint heights are above the terrain; absolute heights follow the terrain's datum"
    )
    return raw


class GeoJSONReader(ModelReader):
    """GeoJSON footprints: ``*.geojson``, or JSON that says ``"FeatureCollection"`` or ``"Feature"``."""

    name = "geojson"
    suffixes = (".geojson",)
    description = "GeoJSON (.geojson)"

    def sniff(self, head: bytes) -> bool:
        return (head.lstrip(b"\xef\xbb\xbf \t\r\n").startswith(b"{") and b'"CityJSON"' not in head
                and (b'"FeatureCollection"' in head or b'"Feature"' in head))

    def sniff_json(self, doc: Any) -> bool:
        return isinstance(doc, dict) and doc.get("type") in ("FeatureCollection", "Feature")

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_footprints(path, crs=options.crs, storey_h_m=options.storey_h_m)


class OGRReader(ModelReader):
    """Footprints that GDAL reads (through pyogrio): GeoPackage, FlatGeobuf, shapefile."""

    name = "ogr"
    suffixes = (".gpkg", ".shp", ".fgb")
    description = "GeoPackage (.gpkg), FlatGeobuf (.fgb), shapefile (.shp)"

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_footprints(path, crs=options.crs, storey_h_m=options.storey_h_m)


READERS = (GeoJSONReader(), OGRReader())
"""What this module registers (:mod:`.registry`)."""
