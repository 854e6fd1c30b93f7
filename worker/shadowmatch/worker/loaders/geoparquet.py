"""Building footprints from GeoParquet (Overture's buildings, GeoPandas' ``to_parquet``), read with pyarrow.

The geometry column is the file's ``geo`` metadata's ``primary_column`` (else ``geometry``), encoded as WKB
or as a GeoArrow native polygon/multipolygon; the CRS is that metadata's ``crs`` (PROJJSON, or absent:
OGC:CRS84, as the GeoParquet spec says), or ``crs=``. Heights, bases and storey counts come from the
columns named in :mod:`shadowmatch.worker.loaders.prisms` (Overture: ``height``, ``min_height``,
``num_floors``, ``min_floor``); ids from ``id`` when present. Only those columns are read. Each row becomes a
prism standing on the terrain, as footprints do; everything is vectorised (pyarrow, shapely 2).
pyarrow is an extra of the worker (``pip install 'shadowmatch-worker[tiles]'``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import RawFile, normalise_crs
from shadowmatch.worker.loaders.prisms import (
    HEIGHT_KEYS,
    LEVEL_KEYS,
    MIN_HEIGHT_KEYS,
    MIN_LEVEL_KEYS,
    PrismTable,
    heights_from_columns,
)

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["READERS", "GeoParquetReader", "read_geoparquet", "table_from_columns"]

_ID_KEYS = ("id", "osm_id", "fid")


def table_from_columns(raw: RawFile, geoms: Any, columns: dict[str, Any], storey_h_m: float,
                       ids: Any = None) -> PrismTable:
    """A :class:`PrismTable` from an array of shapely geometries and property columns (name → (n,) values);
    non-polygonal rows are skipped and counted (as ``None`` geometry)."""
    import shapely

    n = len(geoms)
    geoms = np.asarray(geoms, dtype=object)
    names = np.array([f"#{i}" for i in range(n)], dtype=object)
    if ids is None:
        ids = next((columns[k] for k in _ID_KEYS if k in columns), None)
    idv = np.array([str(v) for v in (ids if ids is not None else names)], dtype=object)
    if ids is not None:
        names = np.array([f"#{i} (id {v})" for i, v in enumerate(idv)], dtype=object)
    gt = shapely.get_type_id(geoms)
    other = (gt != 3) & (gt != 6) & (gt >= 0)
    for t in np.unique(gt[other]):
        mask = gt == t
        why = f"non-polygon geometry ({shapely.GeometryType(int(t)).name.title().replace('string', 'String')})"
        raw.skipped[why] += int(mask.sum())
        raw.examples.setdefault(why, f"feature {names[int(np.argmax(mask))]}")
    geoms = np.where(other, None, geoms)
    roof, base = heights_from_columns(columns, n, storey_h_m, names, raw)
    return PrismTable(geoms, roof, base, idv, names)


def _geo_metadata(path: Path, schema: Any) -> dict[str, Any]:
    meta = schema.metadata or {}
    raw = meta.get(b"geo")
    if raw is None:
        return {}
    try:
        geo = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path}: the GeoParquet 'geo' metadata is not JSON: {exc}") from None
    return geo if isinstance(geo, dict) else {}


def read_geoparquet(path: Path, *, crs: str | None = None, storey_h_m: float = 3.0) -> RawFile:
    """Parse a GeoParquet file of footprints into a :class:`RawFile` with a prism table."""
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ModelError(
            f"{path}: reading GeoParquet needs pyarrow (pip install 'shadowmatch-worker[tiles]' or pip install pyarrow)"
        ) from None
    import shapely

    try:
        pf = pq.ParquetFile(path)
    except Exception as exc:
        raise ModelError(f"{path}: not a Parquet file: {exc}") from None
    schema = pf.schema_arrow
    geo = _geo_metadata(path, schema)
    gcol = str(geo.get("primary_column") or "geometry")
    if gcol not in schema.names:
        raise ModelError(f"{path}: no geometry column {gcol!r} (columns: {', '.join(schema.names)}); is it GeoParquet?")
    cinfo = (geo.get("columns") or {}).get(gcol) or {}
    encoding = str(cinfo.get("encoding", "WKB")).lower()
    want = [c for c in (*HEIGHT_KEYS, *MIN_HEIGHT_KEYS, *LEVEL_KEYS, *MIN_LEVEL_KEYS, *_ID_KEYS) if c in schema.names]
    try:
        table = pf.read(columns=[gcol, *want])
    except Exception as exc:
        raise ModelError(f"{path}: cannot read the Parquet data: {exc}") from None
    col = table.column(gcol).combine_chunks()
    try:
        if encoding == "wkb":
            geoms = shapely.from_wkb(np.asarray(col.to_numpy(zero_copy_only=False), dtype=object), on_invalid="raise")
        elif encoding in ("polygon", "multipolygon"):
            geoms = _from_geoarrow(col, encoding)
        else:
            raise ModelError(f"{path}: geometry encoding {encoding!r} is not read (valid: WKB, polygon, multipolygon)")
    except ModelError:
        raise
    except Exception as exc:
        raise ModelError(f"{path}: bad geometry in column {gcol!r}: {exc}") from None
    declared = cinfo.get("crs", "OGC:CRS84")
    if crs is not None:
        use = normalise_crs(crs, path=path, what="--crs")
    elif declared is None:
        raise ModelError(f"{path}: the geometry column declares an unknown CRS (crs: null); pass one with --crs")
    else:
        text = declared if isinstance(declared, str) else json.dumps(declared)
        use = normalise_crs(text, path=path, what="CRS")
    raw = RawFile(path=path, crs=use, height_datum="ground")
    columns = {c: table.column(c).to_numpy(zero_copy_only=False) for c in want}
    raw.prisms = table_from_columns(raw, geoms, columns, storey_h_m)
    raw.notes.append(f"{path.name}: GeoParquet, {len(geoms)} rows; footprint heights are above the terrain; "
                     "absolute heights follow the terrain's datum")
    return raw


def _from_geoarrow(col: Any, encoding: str) -> Any:
    """Shapely geometries from a GeoArrow native polygon/multipolygon column (interleaved or struct
    coordinates)."""
    import pyarrow as pa
    import shapely

    offsets = []
    arr = col
    depth = 3 if encoding == "multipolygon" else 2
    for _ in range(depth):
        offsets.append(np.asarray(arr.offsets))
        arr = arr.flatten() if hasattr(arr, "flatten") and not isinstance(arr, pa.FixedSizeListArray) else arr.values
    if isinstance(arr, pa.StructArray):
        coords = np.column_stack([np.asarray(arr.field(i)) for i in range(arr.type.num_fields)])
    else:
        width = arr.type.list_size
        coords = np.asarray(arr.flatten()).reshape(-1, width)
    gtype = shapely.GeometryType.MULTIPOLYGON if encoding == "multipolygon" else shapely.GeometryType.POLYGON
    return shapely.from_ragged_array(gtype, coords[:, :2], tuple(offsets[::-1]))


class GeoParquetReader(ModelReader):
    """GeoParquet footprints (WKB or GeoArrow geometry)."""

    name = "geoparquet"
    suffixes = (".parquet", ".geoparquet")
    description = "GeoParquet (.parquet)"

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_geoparquet(path, crs=options.crs, storey_h_m=options.storey_h_m)


READERS = (GeoParquetReader(),)
"""What this module registers (:mod:`.registry`)."""
