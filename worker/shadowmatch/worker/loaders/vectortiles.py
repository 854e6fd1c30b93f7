"""Building footprints from Mapbox Vector Tiles: a tile folder ``z/x/y.pbf`` (or ``.mvt``), MBTiles, or
PMTiles of MVT (PLATEAU, OpenMapTiles, Protomaps basemaps, Overture).

Each Polygon or MultiPolygon feature of the building layer becomes a prism standing on the terrain, with
the heights of :mod:`shadowmatch.worker.loaders.prisms` (PLATEAU's ``z``, OpenMapTiles' ``render_height``
and ``render_min_height``, ``height``/``min_height``, …). The layer is ``layer=``, else the first present
of :data:`DEFAULT_LAYERS`. Only the highest zoom of the source is read (``zoom=`` picks another).

**Seams.** Tiles cut features at their edges and repeat a buffer of them beyond (tippecanoe: 80/4096 of a
tile by default), so a building across a seam arrives as overlapping pieces. In one pixel grid shared by
all tiles (integer tile coordinates, exact in float64), each piece is clipped to its own tile on the
sides where a neighbouring tile is loaded (kept whole towards unloaded tiles, where only its buffer holds
the rest of the building), and the pieces of one feature are united again: by feature id when the layer's
ids are unique within each tile, else the pieces that touch across a seam with the same heights. The
united footprint has no wall along the seam, so the skymasks near a seam are those of the whole building
(tested on the Shinjuku tiles). Ids, when present, become the buildings' ids (``layer:id``).

Decoding uses ``mapbox-vector-tile`` (an extra of the worker: ``pip install 'shadowmatch-worker[tiles]'``);
everything after the decoder is vectorised (shapely 2 array functions).
"""

from __future__ import annotations

import gzip
import math
import re
import sqlite3
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders.base import ModelReader
from shadowmatch.worker.loaders.common import RawFile
from shadowmatch.worker.loaders.prisms import (
    HEIGHT_KEYS,
    LEVEL_KEYS,
    MIN_HEIGHT_KEYS,
    MIN_LEVEL_KEYS,
    PrismTable,
    assemble_features,
    polygonal,
    repair,
    unite_groups,
)
from shadowmatch.worker.loaders.prisms import heights_from_columns as _heights
from shadowmatch.worker.plausible import SKIP_TANGLE

if TYPE_CHECKING:
    from shadowmatch.worker.loaders.options import ModelOptions

__all__ = ["DEFAULT_LAYERS", "MAX_TILE_BYTES", "READERS", "SEAM_VERTEX_TOLERANCE", "VectorTileReader", "is_tile_folder", "read_vector_tiles"]

DEFAULT_LAYERS = ("building", "buildings", "bldg")
"""Building layers tried in order when no ``layer`` is given: OpenMapTiles and Overture (``building``),
Protomaps basemaps (``buildings``), PLATEAU (``bldg``)."""

MAX_TILE_BYTES = 64 * 1024 * 1024
"""Largest decompressed tile [bytes]: a bigger one is refused (a decompression bomb), not read."""

SEAM_VERTEX_TOLERANCE = 1e-6
"""Pixels (of a 4096 tile, 1.5e-7 m at zoom 16): vertices of a united footprint this close to the straight
line through their neighbours are dropped (the seam crossings the cuts made)."""

_PROPS = HEIGHT_KEYS + MIN_HEIGHT_KEYS + LEVEL_KEYS + MIN_LEVEL_KEYS
_SUFFIXES = (".pbf", ".mvt")


def _need_decoder(path: Path) -> Any:
    try:
        import mapbox_vector_tile
    except ImportError:
        raise ModelError(
            f"{path}: reading vector tiles needs mapbox-vector-tile (pip install 'shadowmatch-worker[tiles]' "
            "or pip install mapbox-vector-tile)"
        ) from None
    return mapbox_vector_tile


# --------------------------------------------------------------------------------------------------
# Tile sources: (z, x, y, bytes) of the zoom to read


def is_tile_folder(path: Path) -> bool:
    """Whether ``path`` is a folder of vector tiles: ``Z/X/Y.pbf`` (or ``.mvt``) below it, or ``X/Y.pbf``
    below a folder named by its zoom."""
    return path.is_dir() and (bool(_folder_zooms(path)) or (path.name.isdigit() and _has_tiles(path)))


def _has_tiles(zdir: Path) -> bool:
    return any(f.suffix.lower() in _SUFFIXES for xdir in zdir.iterdir() if xdir.is_dir() and xdir.name.isdigit()
               for f in xdir.iterdir())


def _folder_zooms(path: Path) -> list[int]:
    return sorted(int(d.name) for d in path.iterdir() if d.is_dir() and d.name.isdigit() and _has_tiles(d))


def _folder_tiles(path: Path, zoom: int | None) -> tuple[int, Iterator[tuple[int, int, bytes]]]:
    zooms = _folder_zooms(path)
    if zooms:
        z = zooms[-1] if zoom is None else zoom
        if z not in zooms:
            raise ModelError(f"{path}: no tiles at zoom {z} (zooms present: {zooms})")
        zdir = path / str(z)
    else:
        z = int(path.name)
        if zoom is not None and zoom != z:
            raise ModelError(f"{path}: holds zoom {z}, not {zoom}")
        zdir = path

    def tiles() -> Iterator[tuple[int, int, bytes]]:
        for xdir in sorted(zdir.iterdir(), key=lambda p: p.name):
            if not (xdir.is_dir() and xdir.name.isdigit()):
                continue
            for f in sorted(xdir.iterdir(), key=lambda p: p.name):
                stem = f.name.split(".")[0]
                if f.suffix.lower() in _SUFFIXES and stem.isdigit():
                    yield int(xdir.name), int(stem), f.read_bytes()

    return z, tiles()


def _mbtiles_tiles(path: Path, zoom: int | None) -> tuple[int, Iterator[tuple[int, int, bytes]]]:
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        meta = dict(con.execute("SELECT name, value FROM metadata").fetchall())
        zooms = [r[0] for r in con.execute("SELECT DISTINCT zoom_level FROM tiles ORDER BY zoom_level")]
    except sqlite3.Error as exc:
        raise ModelError(f"{path}: not an MBTiles file (SQLite with 'metadata' and 'tiles' tables): {exc}") from None
    fmt = str(meta.get("format", "pbf")).lower()
    if fmt not in ("pbf", "mvt"):
        raise ModelError(f"{path}: MBTiles of format {fmt!r}; buildings need vector tiles (format 'pbf')")
    if not zooms:
        raise ModelError(f"{path}: the MBTiles file holds no tiles")
    z = max(zooms) if zoom is None else zoom
    if z not in zooms:
        raise ModelError(f"{path}: no tiles at zoom {z} (zooms present: {zooms})")

    def tiles() -> Iterator[tuple[int, int, bytes]]:
        try:
            for x, row, data in con.execute(
                "SELECT tile_column, tile_row, tile_data FROM tiles WHERE zoom_level = ? ORDER BY tile_column, tile_row",
                (z,),
            ):
                yield int(x), (1 << z) - 1 - int(row), bytes(data)  # MBTiles rows count from the south (TMS)
        finally:
            con.close()

    return z, tiles()


def _pmtiles_tiles(path: Path, zoom: int | None) -> tuple[int, Iterator[tuple[int, int, bytes]]]:
    from pmtiles.reader import MmapSource, Reader, all_tiles
    from pmtiles.tile import Compression, TileType

    f = path.open("rb")
    try:
        src = MmapSource(f)
        header = Reader(src).header()
    except Exception as exc:
        f.close()
        raise ModelError(f"{path}: not a PMTiles v3 archive: {exc}") from None
    if header.get("tile_type") != TileType.MVT:
        f.close()
        raise ModelError(
            f"{path}: a PMTiles archive of tile type {header.get('tile_type')!s}, not vector tiles (MVT); "
            "a shadowmatch skymask archive is an output, not a model"
        )
    comp = header.get("tile_compression")
    z = int(header["max_zoom"]) if zoom is None else zoom

    def tiles() -> Iterator[tuple[int, int, bytes]]:
        try:
            for (tz, tx, ty), data in all_tiles(src):
                if tz != z:
                    continue
                if comp == Compression.ZSTD:
                    data = _unzstd(path, data)
                elif comp == Compression.BROTLI:
                    data = _unbrotli(path, data)
                yield int(tx), int(ty), bytes(data)
        except ModelError:
            raise
        except Exception as exc:
            raise ModelError(f"{path}: corrupt PMTiles archive: {exc}") from None
        finally:
            f.close()

    return z, tiles()


def _unzstd(path: Path, data: bytes) -> bytes:
    import zstandard

    try:
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=MAX_TILE_BYTES)
    except zstandard.ZstdError as exc:
        raise ModelError(f"{path}: a tile does not decompress (zstd): {exc}") from None


def _unbrotli(path: Path, data: bytes) -> bytes:
    try:
        import brotli
    except ImportError:
        raise ModelError(f"{path}: tiles are brotli-compressed; pip install brotli to read them") from None
    d = brotli.Decompressor()
    out = d.process(data, output_buffer_limit=MAX_TILE_BYTES) if hasattr(d, "can_accept_more_data") else d.process(data)
    if len(out) >= MAX_TILE_BYTES or not d.is_finished():
        raise ModelError(f"{path}: a tile decompresses to more than {MAX_TILE_BYTES} bytes")
    return bytes(out)


def _gunzip(where: str, data: bytes) -> bytes:
    """``data``, gunzipped when it starts with the gzip magic (MBTiles and folders usually gzip their tiles),
    refusing more than :data:`MAX_TILE_BYTES`."""
    if data[:2] != b"\x1f\x8b":
        return data
    try:
        with gzip.GzipFile(fileobj=__import__("io").BytesIO(data)) as g:
            out = g.read(MAX_TILE_BYTES + 1)
    except (OSError, EOFError) as exc:
        raise ModelError(f"{where}: a gzip-compressed tile does not decompress: {exc}") from None
    if len(out) > MAX_TILE_BYTES:
        raise ModelError(f"{where}: a tile decompresses to more than {MAX_TILE_BYTES} bytes")
    return out


# --------------------------------------------------------------------------------------------------
# Decoding: polygons in one pixel grid


_TILE_FILE = re.compile(r"(\d+)[/\\](\d+)[/\\](\d+)\.(pbf|mvt)$", re.IGNORECASE)


def _source(path: Path, zoom: int | None) -> tuple[int, Iterator[tuple[int, int, bytes]]]:
    suf = path.suffix.lower()
    if path.is_dir():
        return _folder_tiles(path, zoom)
    if suf == ".mbtiles":
        return _mbtiles_tiles(path, zoom)
    if suf == ".pmtiles":
        return _pmtiles_tiles(path, zoom)
    m = _TILE_FILE.search(str(path))
    if not m:
        raise ModelError(f"{path}: a single vector tile must be named Z/X/Y.pbf (its position is in its name)")
    z, x, y = int(m.group(1)), int(m.group(2)), int(m.group(3))
    return z, iter([(x, y, path.read_bytes())])


def _choose_layer(path: Path, layers: dict[str, Any], layer: str | None) -> str | None:
    if layer is not None:
        return layer if layer in layers else None
    for name in DEFAULT_LAYERS:
        if name in layers:
            return name
    raise ModelError(
        f"{path}: no building layer among {sorted(layers)} (tried {', '.join(DEFAULT_LAYERS)}); "
        "name it with layer= / --layer"
    )


class _Pieces:
    """Decoded polygons of every tile, as flat arrays: ring coordinates in the shared pixel grid (tile
    ``x0, y0`` at the origin, ``scale`` pixels per tile), rings → polygons → features → tiles."""

    def __init__(self) -> None:
        self.xy: list[F64] = []
        self.ring_poly: list[int] = []
        self.poly_feat: list[int] = []
        self.feat_tile: list[tuple[int, int]] = []
        self.feat_id: list[Any] = []
        self.feat_name: list[str] = []
        self.props: dict[str, list[Any]] = {k: [] for k in _PROPS}
        self.n_poly = 0

    def add_feature(self, raw: RawFile, tile: tuple[int, int], feat: dict[str, Any], off: F64, s: float,
                    name: str) -> None:
        geom = feat.get("geometry") or {}
        gtype = geom.get("type")
        if gtype == "Polygon":
            polys = [geom.get("coordinates") or []]
        elif gtype == "MultiPolygon":
            polys = geom.get("coordinates") or []
        else:
            raw.skip(f"non-polygon geometry ({gtype})", name)
            return
        fi = len(self.feat_tile)
        added = False
        for rings in polys:
            good = [np.asarray(r, dtype=np.float64) for r in rings]
            if not good or len(good[0]) < 4:
                continue  # an outer ring of fewer than 3 distinct vertices
            for r in good:
                if r.ndim == 2 and len(r) >= 4:
                    self.xy.append(r * s + off)
                    self.ring_poly.append(self.n_poly)
            self.poly_feat.append(fi)
            self.n_poly += 1
            added = True
        if not added:
            raw.skip("fewer than 3 distinct vertices", name)
            return
        self.feat_tile.append(tile)
        self.feat_id.append(feat.get("id"))
        self.feat_name.append(name)
        props = feat.get("properties") or {}
        for k, col in self.props.items():
            col.append(props.get(k))


def _decode_all(path: Path, raw: RawFile, layer: str | None,
                zoom: int | None) -> tuple[int, _Pieces, tuple[int, int], set[tuple[int, int]], float, str]:
    mvt = _need_decoder(path)
    z, tiles = _source(path, zoom)
    pieces = _Pieces()
    loaded: set[tuple[int, int]] = set()
    origin: tuple[int, int] | None = None
    scale = 4096.0
    chosen: str | None = None
    for tx, ty, data in tiles:
        where = f"{path} tile {z}/{tx}/{ty}"
        if not 0 <= tx < (1 << z) or not 0 <= ty < (1 << z):
            raise ModelError(f"{where}: tile position outside zoom {z}")
        try:
            layers = mvt.decode(_gunzip(where, data), default_options={"y_coord_down": True})
        except ModelError:
            raise
        except Exception as exc:
            raise ModelError(f"{where}: not a vector tile (Mapbox Vector Tile protobuf): {exc}") from None
        loaded.add((tx, ty))
        name = _choose_layer(path, layers, layer) if chosen is None else chosen
        if name is None or name not in layers:
            continue
        chosen = name
        lay = layers[name]
        extent = float(lay.get("extent") or 4096)
        if origin is None:
            origin = (tx, ty)
        off = np.array([(tx - origin[0]) * scale, (ty - origin[1]) * scale])
        s = scale / extent
        for i, feat in enumerate(lay.get("features", [])):
            fid = feat.get("id")
            pieces.add_feature(raw, (tx, ty), feat, off, s,
                               f"{name} #{i} of tile {z}/{tx}/{ty}" + (f" (id {fid})" if fid is not None else ""))
    if not loaded:
        raise ModelError(f"{path}: no vector tiles at zoom {z}")
    if chosen is None:
        raise ModelError(f"{path}: no layer {layer!r} in any tile (pass the building layer's name with --layer)")
    raw.notes.append(f"{path.name}: vector tiles, layer {chosen!r}, zoom {z}, {len(loaded)} tiles")
    return z, pieces, origin or (0, 0), loaded, scale, chosen


def _clip_boxes(tiles: list[tuple[int, int]], loaded: set[tuple[int, int]], origin: tuple[int, int], scale: float) -> F64:
    """Per tile, the box its pieces keep: the tile, opened (to ±inf) on each side with no loaded neighbour."""
    big = 1e12
    out = np.empty((len(tiles), 4))
    for i, (tx, ty) in enumerate(tiles):
        x0 = (tx - origin[0]) * scale
        y0 = (ty - origin[1]) * scale
        out[i] = (
            x0 if (tx - 1, ty) in loaded else -big,
            y0 if (tx, ty - 1) in loaded else -big,
            x0 + scale if (tx + 1, ty) in loaded else big,
            y0 + scale if (tx, ty + 1) in loaded else big,
        )
    return out


def _merge_seams(geoms: Any, tiles: I64, heights: F64, ids: list[Any], tile_of: list[tuple[int, int]]) -> I64:
    """Group numbers uniting the pieces of one feature across tiles: by id when the ids are unique within
    every tile, else pieces that touch across tiles with the same heights (connected components)."""
    import shapely
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(geoms)
    have_ids = n > 0 and all(i is not None for i in ids)
    if have_ids:
        keys = Counter(zip(tiles.tolist(), ids, strict=True))
        if max(keys.values()) == 1:
            _, grp = np.unique(np.array([str(i) for i in ids]), return_inverse=True)
            return grp.astype(np.int64)
    tree = shapely.STRtree(geoms)
    a, b = tree.query(geoms, predicate="intersects")
    keep = (a < b) & (tiles[a] != tiles[b]) & np.all(heights[a] == heights[b], axis=1)
    a, b = a[keep], b[keep]
    m = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, grp = connected_components(m, directed=False)
    return grp.astype(np.int64)


def read_vector_tiles(path: Path, *, layer: str | None = None, zoom: int | None = None,
                      storey_h_m: float = 3.0) -> RawFile:
    """Parse the building layer of a vector-tile source into a :class:`RawFile` with a
    :class:`~shadowmatch.worker.loaders.prisms.PrismTable` (lon/lat, heights above the terrain)."""
    import shapely

    raw = RawFile(path=path, crs="OGC:CRS84", height_datum="ground")
    z, p, origin, loaded, scale, lname = _decode_all(path, raw, layer, zoom)
    n_feat = len(p.feat_tile)
    feats, tangled, n_fixed = repair(assemble_features(p.xy, p.ring_poly, p.poly_feat, n_feat))
    if tangled.any():
        raw.skipped[SKIP_TANGLE] += int(tangled.sum())
        raw.examples.setdefault(SKIP_TANGLE, f"feature {p.feat_name[int(np.argmax(tangled))]}")
        feats[tangled] = None
    if n_fixed:
        raw.notes.append(f"{path.name}: {n_fixed} self-intersecting polygons repaired (make_valid)")
    names = np.array(p.feat_name, dtype=object)
    cols = {k: np.array(v, dtype=object) for k, v in p.props.items() if any(x is not None for x in v)}
    roof, base = _heights(cols, n_feat, storey_h_m, names, raw)
    # clip each piece to its tile where a neighbour is loaded, then unite the pieces of each feature
    tile_list = sorted(set(p.feat_tile))
    tindex = {t: i for i, t in enumerate(tile_list)}
    tiles = np.array([tindex[t] for t in p.feat_tile], dtype=np.int64)
    boxes = _clip_boxes(tile_list, loaded, origin, scale)[tiles]
    keep = ~shapely.is_missing(feats)
    if keep.any():
        b = shapely.bounds(feats[keep])
        out = np.flatnonzero(keep)[(b[:, 0] < boxes[keep, 0]) | (b[:, 1] < boxes[keep, 1]) |
                                   (b[:, 2] > boxes[keep, 2]) | (b[:, 3] > boxes[keep, 3])]
        if len(out):
            feats[out] = polygonal(shapely.intersection(feats[out], shapely.box(*boxes[out].T)))
    keep &= ~shapely.is_missing(feats)
    keep[keep] &= ~shapely.is_empty(feats[keep])
    idx = np.flatnonzero(keep)
    grp = _merge_seams(feats[idx], tiles[idx], np.column_stack([roof[idx], base[idx]]), [p.feat_id[i] for i in idx],
                       p.feat_tile)
    geoms, first = unite_groups(feats[idx], grp)
    rows = idx[first]
    n_merged = len(idx) - len(rows)
    united = np.bincount(grp)[np.sort(np.unique(grp))] > 1
    if united.any():
        # The cuts left a vertex where the outline crossed the seam, on the straight edge between two of the
        # building's own vertices (to rounding): drop it, so that the outline is the building's, whatever
        # the tiling (a straight line in the tiles' Mercator grid is not straight in the local frame).
        geoms[united] = shapely.simplify(geoms[united], SEAM_VERTEX_TOLERANCE)
    if n_merged:
        raw.notes.append(f"{path.name}: {n_merged} pieces of buildings cut by tile edges united with their other parts")
    geoms = polygonal(geoms)
    # pixel grid → lon/lat
    n_px = scale * (1 << z)

    def to_lonlat(xy: F64) -> F64:
        gx = (xy[:, 0] + origin[0] * scale) / n_px
        gy = (xy[:, 1] + origin[1] * scale) / n_px
        lon = gx * 360.0 - 180.0
        lat = np.degrees(np.arctan(np.sinh(math.pi * (1.0 - 2.0 * gy))))
        return np.column_stack([lon, lat])

    geoms = shapely.transform(geoms, to_lonlat)
    fid = [p.feat_id[i] for i in rows]
    ids = np.array([f"{lname}:{f}" if f is not None else f"{lname}#{r}" for f, r in zip(fid, rows, strict=True)],
                   dtype=object)
    raw.prisms = PrismTable(geoms, roof[rows], base[rows], ids, names[rows])
    raw.notes.append(f"{path.name}: heights above the ground ({', '.join(HEIGHT_KEYS)}); absolute heights follow "
                     "the terrain's datum")
    return raw


class VectorTileReader(ModelReader):
    """Mapbox vector tiles: a ``Z/X/Y.pbf`` folder, MBTiles, PMTiles, or one ``Z/X/Y.pbf`` tile."""

    name = "mvt"
    suffixes = (".mbtiles", ".pmtiles", ".pbf", ".mvt")
    description = "vector tiles (a Z/X/Y.pbf folder, .mbtiles, .pmtiles)"
    folder = "a vector-tile folder (Z/X/Y.pbf)"

    def takes_folder(self, path: Path) -> bool:
        return is_tile_folder(path)

    def read(self, path: Path, options: ModelOptions) -> RawFile:
        return read_vector_tiles(path, layer=options.layer, zoom=options.zoom, storey_h_m=options.storey_h_m)


READERS = (VectorTileReader(),)
"""What this module registers (:mod:`.registry`)."""
