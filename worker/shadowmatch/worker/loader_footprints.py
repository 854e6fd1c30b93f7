"""Building footprints with heights: GeoJSON (stdlib json) and GeoPackage / shapefile (pyogrio).

Each Polygon or MultiPolygon feature becomes one LoD1 prism standing on the terrain:

* height above the ground [m] from the first property present of ``height``, ``measuredHeight``,
  ``building:height``; else ``building:levels`` (or ``levels``) × ``storey_h_m`` (default 3 m);
  values like ``"12 m"`` are read; a feature without any of them is skipped and counted;
* ``min_height`` (or ``building:min_height``, ``base_height``) lifts the base above the ground
  (elevated parts, bridges between towers); ``building:min_level`` × storey height likewise;
* roof = terrain under the footprint (mean over its outer vertices and an inner point) + height; base = terrain (minimum) +
  min_height; the height datum is that of the terrain (``ground_h_m`` / DEM).
* CRS: GeoJSON (RFC 7946) is WGS84 lon/lat unless a legacy ``crs`` member names another; a GeoPackage
  declares its own; ``crs=`` overrides either.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loader_common import RawBuilding, RawFile, normalise_crs, parse_json

__all__ = ["feature_height_m", "read_footprints"]

_NUM = re.compile(r"^\s*([-+]?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)\s*(m|meter|meters|metre|metres)?\s*$")


def _num(v: Any, raw: RawFile, feature: str, key: str) -> float | None:
    if v is None or v == "":
        return None
    if isinstance(v, bool):
        raise raw.error(feature, f"property {key!r} is a boolean, expected a number of metres")
    if isinstance(v, int | float):
        return float(v)
    m = _NUM.match(str(v))
    if not m:
        raise raw.error(feature, f"property {key!r} = {v!r} is not a number (valid: 12, 12.5, '12 m')")
    return float(m.group(1))


def feature_height_m(props: dict[str, Any], storey_h_m: float, raw: RawFile, feature: str) -> tuple[float | None, float]:
    """(height above ground [m] or None, base above ground [m]) from a feature's properties."""
    h = _first_number(props, ("height", "measuredHeight", "building:height"), raw, feature)
    if h is None:
        levels = _first_number(props, ("building:levels", "levels"), raw, feature)
        if levels is not None:
            h = levels * storey_h_m
    base = _first_number(props, ("min_height", "building:min_height", "base_height"), raw, feature)
    if base is None:
        min_level = _first_number(props, ("building:min_level",), raw, feature)
        base = 0.0 if min_level is None else min_level * storey_h_m
    return h, base


def _first_number(props: dict[str, Any], keys: tuple[str, ...], raw: RawFile, feature: str) -> float | None:
    """The value [m] of the first of ``keys`` present in ``props`` with a value, or None."""
    for key in keys:
        if key in props:
            v = _num(props[key], raw, feature, key)
            if v is not None:
                return v
    return None


def _add_polygon(raw: RawFile, coords: Any, feature: str) -> list[int]:
    if not isinstance(coords, list) or not coords:
        raise raw.error(feature, "Polygon coordinates must be a list of rings ([[[x, y], …], …])")
    rings = []
    for ring in coords:
        try:
            a = np.asarray(ring, dtype=np.float64)
        except (TypeError, ValueError):
            raise raw.error(feature, "a ring is not a list of [x, y] or [x, y, z] numbers") from None
        if a.ndim != 2 or a.shape[1] not in (2, 3):
            if a.size == 0:
                a = np.zeros((0, 2))
            else:
                raise raw.error(feature, f"a ring has shape {a.shape}, expected (k, 2) or (k, 3) positions")
        rings.append(raw.add(a[:, :2] if len(a) else np.zeros((0, 2))))
    return rings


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


def _features_ogr(path: Path) -> tuple[list[tuple[Any, dict[str, Any], str]], str | None]:
    try:
        import pyogrio.raw
        import shapely
    except ImportError:
        raise ModelError(
            f"{path}: reading GeoPackage/shapefile footprints needs pyogrio (pip install pyogrio); "
            "or convert the file to GeoJSON, which needs nothing"
        ) from None
    try:
        meta, fids, geoms, fields = pyogrio.raw.read(path)
    except Exception as exc:
        raise ModelError(f"{path}: cannot read it with GDAL/pyogrio: {exc}") from None
    names = list(meta.get("fields", []))
    out = []
    for i in range(len(geoms)):
        props = {n: (fields[k][i].item() if hasattr(fields[k][i], "item") else fields[k][i]) for k, n in enumerate(names)}
        g = geoms[i]
        gj = None
        if g is not None:
            try:
                gj = json.loads(shapely.to_geojson(shapely.from_wkb(g)))
            except Exception as exc:
                raise ModelError(f"{path}: feature #{i} (fid {fids[i] if fids is not None else i}): bad geometry: {exc}") from None
        fid = fids[i] if fids is not None else i
        out.append((gj, props, f"#{i} (fid {fid})"))
    return out, meta.get("crs")


def read_footprints(path: Path, *, crs: str | None = None, storey_h_m: float = 3.0) -> RawFile:
    """Parse GeoJSON / GeoPackage footprints into prisms (heights above the terrain)."""
    if path.suffix.lower() in (".gpkg", ".shp", ".fgb"):
        feats, declared = _features_ogr(path)
        default = None
    else:
        feats, declared = _features_geojson(path)
        default = "OGC:CRS84"
    if crs is not None:
        use = normalise_crs(crs, path=path, what="--crs")
    elif declared:
        use = normalise_crs(declared, path=path, what="CRS")
    elif default:
        use = default
    else:
        raise ModelError(f"{path}: the file declares no CRS; pass one with --crs / crs=, e.g. EPSG:28992")
    raw = RawFile(path=path, crs=use, height_datum="ground")
    raw.notes.append(
        f"{path.name}: footprint heights are above the terrain; absolute heights follow the terrain's datum"
    )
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
        h, base = feature_height_m(props, storey_h_m, raw, feature)
        if h is None:
            raw.skip("no height property (height, measuredHeight, building:levels)", feature)
            continue
        if not np.isfinite(h) or h <= 0:
            raw.skip("height not positive", feature)
            continue
        fps = [_add_polygon(raw, p, feature) for p in polys]
        fid = props.get("id") or props.get("osm_id") or name.split(" ")[0]
        raw.buildings.append(
            RawBuilding(id=str(fid), kind="prism", footprints=fps, roof_rel_m=h, base_rel_m=base, attributes={"height_m": h})
        )
    return raw
