"""Generated vector tiles of known buildings across tile seams (as tippecanoe cuts them: each tile holds
its features clipped to the tile plus a buffer), written as a Z/X/Y.pbf folder, MBTiles and PMTiles.

The buildings are defined in the zoom's pixel grid (4096 per tile, integer vertices), so the tiles hold
them without rounding, and as GeoJSON in lon/lat (the reference every loader result is compared with).
"""

from __future__ import annotations

import gzip
import json
import math
import sqlite3
from pathlib import Path

import numpy as np

Z = 16
X0, Y0 = 58197, 25803
EXTENT = 4096
BUFFER = 80


def buildings() -> list[tuple[object, float, float]]:
    """(polygon in pixels relative to tile (X0, Y0), height [m], min height [m]): a 2 × 2 block of tiles
    with buildings across the vertical seam, the horizontal seam, the corner, a slanted one, one with a
    courtyard, and some inside one tile."""
    import shapely

    s = EXTENT
    out = [
        (shapely.box(s - 300, 1000, s + 250, 1400), 30.0, 0.0),  # across the vertical seam
        (shapely.box(1500, s - 200, 1900, s + 350), 55.0, 0.0),  # across the horizontal seam
        (shapely.box(s - 150, s - 120, s + 200, s + 180), 80.0, 0.0),  # across the corner: four tiles
        # slanted at 45°, so that the buffer's cut lines cross it at whole pixels (no rounding in the tiles)
        (shapely.Polygon([(s - 300, 2500), (s + 100, 2100), (s + 400, 2400), (s, 2800)]), 22.0, 0.0),
        (shapely.box(s - 500, s + 900, s + 500, s + 1700).difference(shapely.box(s - 200, s + 1100, s + 200, s + 1500)),
         40.0, 0.0),  # a courtyard across the seam
        (shapely.box(600, 600, 900, 800), 12.0, 0.0),
        (shapely.box(2 * s - 900, 2 * s - 900, 2 * s - 500, 2 * s - 400), 100.0, 20.0),  # elevated part
        (shapely.box(s + 1200, 300, s + 1600, 700), 18.0, 0.0),
    ]
    return out


def pixel_to_lonlat(xy: np.ndarray) -> np.ndarray:
    n = EXTENT * (1 << Z)
    gx = (xy[:, 0] + X0 * EXTENT) / n
    gy = (xy[:, 1] + Y0 * EXTENT) / n
    return np.column_stack([gx * 360 - 180, np.degrees(np.arctan(np.sinh(math.pi * (1 - 2 * gy))))])


def reference_geojson(path: Path) -> Path:
    """The buildings whole, as GeoJSON footprints in lon/lat."""
    import shapely

    feats = []
    for i, (g, h, mh) in enumerate(buildings()):
        ll = shapely.transform(g, pixel_to_lonlat)
        feats.append({"type": "Feature", "properties": {"id": f"b{i}", "height": h, "min_height": mh},
                      "geometry": json.loads(shapely.to_geojson(ll))})
    path.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return path


def tiles(*, ids: bool = True, layer: str = "bldg", height_key: str = "z") -> dict[tuple[int, int], bytes]:
    """The 2 × 2 tiles, each with its features clipped to the tile plus :data:`BUFFER` pixels."""
    import mapbox_vector_tile
    import shapely

    out = {}
    for tx in range(2):
        for ty in range(2):
            box = shapely.box(tx * EXTENT - BUFFER, ty * EXTENT - BUFFER, (tx + 1) * EXTENT + BUFFER,
                              (ty + 1) * EXTENT + BUFFER)
            feats = []
            for i, (g, h, mh) in enumerate(buildings()):
                piece = g.intersection(box)
                if piece.is_empty:
                    continue
                local = shapely.transform(piece, lambda c, tx=tx, ty=ty: c - [tx * EXTENT, ty * EXTENT])
                props = {height_key: h}
                if mh:
                    props["min_height"] = mh
                f = {"geometry": local.wkt, "properties": props}
                if ids:
                    f["id"] = 1000 + i
                feats.append(f)
            out[(X0 + tx, Y0 + ty)] = mapbox_vector_tile.encode(
                [{"name": layer, "features": feats}], default_options={"y_coord_down": True, "extents": EXTENT})
    return out


def write_folder(root: Path, data: dict[tuple[int, int], bytes], *, gzipped: bool = False) -> Path:
    for (x, y), b in data.items():
        d = root / str(Z) / str(x)
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{y}.pbf").write_bytes(gzip.compress(b) if gzipped else b)
    return root


def write_mbtiles(path: Path, data: dict[tuple[int, int], bytes], fmt: str = "pbf") -> Path:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE metadata (name text, value text)")
    con.execute("CREATE TABLE tiles (zoom_level integer, tile_column integer, tile_row integer, tile_data blob)")
    con.executemany("INSERT INTO metadata VALUES (?, ?)", [("name", "test"), ("format", fmt)])
    con.executemany("INSERT INTO tiles VALUES (?, ?, ?, ?)",
                    [(Z, x, (1 << Z) - 1 - y, gzip.compress(b)) for (x, y), b in data.items()])
    con.commit()
    con.close()
    return path


def write_pmtiles(path: Path, data: dict[tuple[int, int], bytes]) -> Path:
    from pmtiles.tile import Compression, TileType, zxy_to_tileid
    from pmtiles.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        for (x, y), b in sorted(data.items(), key=lambda kv: zxy_to_tileid(Z, *kv[0])):
            w.write_tile(zxy_to_tileid(Z, x, y), gzip.compress(b))
        lon, lat = pixel_to_lonlat(np.array([[0.0, 2 * EXTENT], [2 * EXTENT, 0.0]])).T
        w.finalize(
            {"tile_type": TileType.MVT, "tile_compression": Compression.GZIP, "min_zoom": Z, "max_zoom": Z,
             "min_lon_e7": int(lon[0] * 1e7), "min_lat_e7": int(lat[0] * 1e7), "max_lon_e7": int(lon[1] * 1e7),
             "max_lat_e7": int(lat[1] * 1e7), "center_zoom": Z, "center_lon_e7": int(lon.mean() * 1e7),
             "center_lat_e7": int(lat.mean() * 1e7)},
            {"vector_layers": [{"id": "bldg", "fields": {"z": "Number"}}]},
        )
    return path
