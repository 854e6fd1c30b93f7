"""Vector tiles (folder, MBTiles, PMTiles), GeoParquet and FlatGeobuf footprints; seams of tiled buildings.

Generated tiles of known buildings cut at the seams (tests/worker/vectortile_fixture.py) must load as the
whole buildings, with the skymasks of the whole buildings; the nine real PLATEAU tiles of Shinjuku must
load with their pieces united and the same skymasks at the seams as a reference made without clipping.
"""

from __future__ import annotations

import gzip
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model
from tests.conftest import require
from tests.worker import vectortile_fixture as vt

pytest.importorskip("mapbox_vector_tile")
shapely = pytest.importorskip("shapely")


def _by_height(m):  # one footprint per height in the fixture (they are distinct)
    return {round(b.roof_h_m - b.base_h_m if b.attributes.get("height_m") is None else b.attributes["height_m"], 6): b
            for b in m.buildings}


def _skymask_el(model, px, py, n_az=360):
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.skymask import skymask

    return skymask(px, py, np.full(len(px), 1.5), model_edges(model), n_az, bins=False).el_deg


def _seam_points(model, ref):
    """Outdoor points of ``ref`` (local frame) along the fixture's seams."""
    from shadowmatch.core.geodesy import geodetic_to_enu
    from shadowmatch.worker.grid import Footprints

    lon, lat = vt.pixel_to_lonlat(np.array([[vt.EXTENT, vt.EXTENT]]))[0]
    se, sn, _ = geodetic_to_enu(lat, lon, 0.0, model.origin_lat_deg, model.origin_lon_deg, 0.0)
    t = np.linspace(-280, 280, 57)
    px = np.concatenate([np.full_like(t, float(se)) + 0.3, t + float(se)])
    py = np.concatenate([t + float(sn), np.full_like(t, float(sn)) - 0.3])
    out = ~Footprints(ref).indoor(px, py)
    return px[out], py[out]


@pytest.mark.parametrize("kind", ["folder", "folder-gzip", "mbtiles", "pmtiles", "folder-no-ids"])
def test_tiled_buildings_load_whole_with_the_skymasks_of_the_whole(tmp_path: Path, kind: str) -> None:
    data = vt.tiles(ids=kind != "folder-no-ids")
    if kind.startswith("folder"):
        src = vt.write_folder(tmp_path / "tiles", data, gzipped=kind == "folder-gzip")
    elif kind == "mbtiles":
        src = vt.write_mbtiles(tmp_path / "b.mbtiles", data)
    else:
        src = vt.write_pmtiles(tmp_path / "b.pmtiles", data)
    ref = load_model(vt.reference_geojson(tmp_path / "ref.geojson"))
    m = load_model(src, origin=(ref.origin_lat_deg, ref.origin_lon_deg))
    assert m.height_datum == "ground" and ref.height_datum == "ground"
    assert len(m.buildings) == len(ref.buildings) == len(vt.buildings())
    got, want = _by_height(m), _by_height(ref)
    assert set(got) == set(want)
    for h, b in want.items():  # the same footprint (to float rounding), the same heights
        assert got[h].footprint.symmetric_difference(b.footprint).area < 1e-6
        assert got[h].base_h_m == pytest.approx(b.base_h_m) and got[h].roof_h_m == pytest.approx(b.roof_h_m)
    if kind != "folder-no-ids":
        assert any(b.id.startswith("bldg:10") for b in m.buildings)
    px, py = _seam_points(m, ref)
    assert len(px) > 80
    np.testing.assert_allclose(_skymask_el(m, px, py), _skymask_el(ref, px, py), atol=1e-6)


def test_unmerged_pieces_would_differ(tmp_path: Path) -> None:
    """Without uniting, a building cut at a seam is two prisms with a wall between them: the loader's result
    has fewer edges than the pieces (no wall along the seam), and no edge lies on the seam."""
    from shadowmatch.core.geodesy import geodetic_to_enu
    from shadowmatch.worker.edgesets import model_edges

    m = load_model(vt.write_folder(tmp_path / "t", vt.tiles()))
    e = model_edges(m).edges_m
    lon, lat = vt.pixel_to_lonlat(np.array([[vt.EXTENT, vt.EXTENT]]))[0]
    se, sn, _ = geodetic_to_enu(lat, lon, 0.0, m.origin_lat_deg, m.origin_lon_deg, 0.0)
    on_x = (np.abs(e[:, 0] - se) < 1e-3) & (np.abs(e[:, 3] - se) < 1e-3)
    on_y = (np.abs(e[:, 1] - sn) < 1e-3) & (np.abs(e[:, 4] - sn) < 1e-3)
    assert not (on_x | on_y).any()


def test_layer_height_keys_and_errors(tmp_path: Path) -> None:
    src = vt.write_folder(tmp_path / "a", vt.tiles(layer="building", height_key="render_height"))
    assert len(load_model(src).buildings) == len(vt.buildings())  # default layer 'building', render_height
    other = vt.write_folder(tmp_path / "b", vt.tiles(layer="roads"))
    with pytest.raises(ModelError, match=r"no building layer among \['roads'\].*--layer"):
        load_model(other)
    assert len(load_model(other, layer="roads").buildings) == len(vt.buildings())
    with pytest.raises(ModelError, match="no layer 'nope'"):
        load_model(src, layer="nope")
    with pytest.raises(ModelError, match="no tiles at zoom 15"):
        load_model(src, zoom=15)
    # a corrupt tile, a gzip bomb, a raster MBTiles, a skymask archive, a plain folder
    bad = vt.write_folder(tmp_path / "c", {(vt.X0, vt.Y0): b"\x1a\xff\xff\xff garbage"})
    with pytest.raises(ModelError, match=r"tile 16/58197/25803: not a vector tile"):
        load_model(bad)
    bomb = vt.write_folder(tmp_path / "d", {(vt.X0, vt.Y0): gzip.compress(b"\0" * (65 * 1024 * 1024))})
    with pytest.raises(ModelError, match="decompresses to more than"):
        load_model(bomb)
    with pytest.raises(ModelError, match="MBTiles of format 'png'"):
        load_model(vt.write_mbtiles(tmp_path / "r.mbtiles", vt.tiles(), fmt="png"))
    with pytest.raises(ModelError, match="not an MBTiles file"):
        (tmp_path / "x.mbtiles").write_bytes(b"not sqlite at all, just bytes" * 10)
        load_model(tmp_path / "x.mbtiles")
    (tmp_path / "plain").mkdir()
    with pytest.raises(ModelError, match="not a vector-tile folder"):
        load_model(tmp_path / "plain")
    with pytest.raises(ModelError, match=r"named Z/X/Y\.pbf"):
        (tmp_path / "one.pbf").write_bytes(vt.tiles()[(vt.X0, vt.Y0)])
        load_model(tmp_path / "one.pbf")
    one = next((tmp_path / "a" / "16").glob("*/*.pbf"))
    assert load_model(one).buildings  # a single tile, its position from its path


def test_a_skymask_archive_is_not_a_model(canyon_path: Path) -> None:
    with pytest.raises(ModelError, match="not vector tiles"):
        load_model(canyon_path)


def test_geoparquet_wkb_and_native_and_flatgeobuf(tmp_path: Path) -> None:
    pa = pytest.importorskip("pyarrow")
    pq = pytest.importorskip("pyarrow.parquet")
    import json

    from pyproj import CRS

    polys = [shapely.box(85000 + 30 * i, 447000, 85020 + 30 * i, 447015) for i in range(4)]
    polys[3] = shapely.MultiPolygon([shapely.box(85090, 447000, 85100, 447015), shapely.box(85105, 447000, 85110, 447015)])
    cols = {"id": ["a", "b", "c", "d"], "height": [10.0, None, None, 12.0], "num_floors": [None, 4, None, None],
            "min_height": [None, None, None, 2.0]}
    crs = json.loads(CRS.from_epsg(28992).to_json())
    for enc in ("WKB", "native"):
        if enc == "WKB":
            geom = pa.array(shapely.to_wkb(polys).tolist(), type=pa.binary())
            meta_enc = "WKB"
        else:
            gtype, coords, offsets = shapely.to_ragged_array([shapely.MultiPolygon([p]) if p.geom_type == "Polygon"
                                                              else p for p in polys])
            arr = pa.FixedSizeListArray.from_arrays(pa.array(coords.ravel()), 2)
            for off in offsets:
                arr = pa.ListArray.from_arrays(pa.array(off.astype(np.int32)), arr)
            geom, meta_enc = arr, "multipolygon"
        t = pa.table({"geometry": geom, **{k: pa.array(v) for k, v in cols.items()}})
        geo = {"version": "1.1.0", "primary_column": "geometry",
               "columns": {"geometry": {"encoding": meta_enc, "crs": crs, "geometry_types": ["Polygon"]}}}
        t = t.replace_schema_metadata({b"geo": json.dumps(geo).encode()})
        p = tmp_path / f"b_{enc}.parquet"
        pq.write_table(t, p)
        m = load_model(p, ground_h_m=1.0, storey_h_m=3.0)
        b = {x.id: x for x in m.buildings}
        assert set(b) == {"a", "b", "d"} and m.skipped == {"no height property (height, measuredHeight, building:levels)": 1}
        assert b["a"].roof_h_m == 11.0 and b["b"].roof_h_m == 13.0 and b["d"].base_h_m == 3.0
        assert b["a"].footprint.area == pytest.approx(300.0, rel=1e-3)
        assert b["d"].footprint.geom_type == "MultiPolygon" and m.height_datum == "unknown"  # ground_h_m given
    pyogrio = pytest.importorskip("pyogrio")
    fgb = tmp_path / "b.fgb"
    pyogrio.raw.write(fgb, np.array(shapely.to_wkb(polys[:3]), dtype=object), [np.array([10.0, 20.0, 30.0])],
                      ["height"], geometry_type="Polygon", crs="EPSG:28992", driver="FlatGeobuf")
    m = load_model(fgb)
    assert sorted(x.roof_h_m for x in m.buildings) == [10.0, 20.0, 30.0] and m.height_datum == "ground"
    with pytest.raises(ModelError, match="not a Parquet file"):
        (tmp_path / "bad.parquet").write_bytes(b"PAR1 not really")
        load_model(tmp_path / "bad.parquet")


# --------------------------------------------------------------------------------------------------
# The real Shinjuku tiles (PLATEAU LoD2 roofs as MVT)

SHINJUKU = "tokyo_plateau/shinjuku_lod2_mvt"


@pytest.mark.shared_data
def test_shinjuku_tiles_load(shared_data: Path) -> None:
    src = require(shared_data / SHINJUKU)
    m = load_model(src)
    h = np.array([b.roof_h_m for b in m.buildings])
    # 27,611 pieces: those of one roof across seams united (611), touching roof parts of one height united (1,312)
    assert 23_500 < len(m.buildings) < 25_000
    assert h.max() == pytest.approx(261.66, abs=0.01) and 19 < np.median(h) < 22
    assert m.height_datum == "ground" and m.skipped == {}
    assert any("united" in n for n in m.notes)


def _reference_pieces(src: Path, origin: tuple[float, float], tmp: Path):
    """The Shinjuku buildings as each tile has them inside itself, one prism per piece, never united: every
    feature of every tile clipped to its tile (left whole towards the outside of the nine tiles, as the
    loader does), one feature at a time; as GeoJSON footprints. Each tile is the authority inside itself
    (a buffer copy in a neighbour is not always the same polygon: tippecanoe clips each tile on its own)."""
    import json

    import mapbox_vector_tile

    big = 1e9
    n = 4096 * 2**16
    feats = []
    for f in sorted(src.glob("16/*/*.pbf")):
        tx, ty = int(f.parent.name) - 58197, int(f.stem) - 25803
        box = shapely.box(tx * 4096 if tx > 0 else -big, ty * 4096 if ty > 0 else -big,
                          (tx + 1) * 4096 if tx < 2 else big, (ty + 1) * 4096 if ty < 2 else big)
        d = mapbox_vector_tile.decode(f.read_bytes(), default_options={"y_coord_down": True})
        for ft in d["bldg"]["features"]:
            g = shapely.geometry.shape(ft["geometry"])
            g = g if g.is_valid else shapely.make_valid(g)
            g = shapely.transform(g, lambda c, tx=tx, ty=ty: c + np.array([tx, ty]) * 4096).intersection(box)
            polys = [p for p in getattr(g, "geoms", [g]) if p.geom_type == "Polygon" and p.area > 0]
            for k, poly in enumerate(polys):
                ll = shapely.transform(poly, lambda c: np.column_stack([(c[:, 0] + 58197 * 4096) / n * 360 - 180, np.degrees(
                    np.arctan(np.sinh(math.pi * (1 - 2 * (c[:, 1] + 25803 * 4096) / n))))]))
                feats.append({"type": "Feature", "properties": {"id": f"{f.parent.name}/{f.stem}/{ft['id']}/{k}",
                                                                "z": ft["properties"]["z"]},
                              "geometry": json.loads(shapely.to_geojson(ll))})
    p = tmp / "ref.geojson"
    p.write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    return load_model(p, origin=origin, merge_coplanar=False)


def _seam_lines(m) -> tuple[list[float], list[float], Any]:
    """East of the two inner vertical seams and north of the two inner horizontal ones at the nine tiles'
    centre [m, model frame], and a function counting the edges that lie along a seam (both ends within 1 cm
    of it; the seams are sampled every few metres: a parallel is not straight in the local frame)."""
    from shadowmatch.core.geodesy import geodetic_to_enu

    n = 4096 * 2**16

    def lon(px: Any) -> Any:
        return np.asarray(px) / n * 360 - 180

    def lat(py: Any) -> Any:
        return np.degrees(np.arctan(np.sinh(math.pi * (1 - 2 * np.asarray(py) / n))))

    s = np.linspace(0, 3 * 4096, 600)
    vert = [geodetic_to_enu(lat(25803 * 4096 + s), np.full_like(s, lon((58197 + k) * 4096)), 0.0,
                            m.origin_lat_deg, m.origin_lon_deg, 0.0)[:2] for k in (1, 2)]
    hori = [geodetic_to_enu(np.full_like(s, lat((25803 + k) * 4096)), lon(58197 * 4096 + s), 0.0,
                            m.origin_lat_deg, m.origin_lon_deg, 0.0)[:2] for k in (1, 2)]

    def count(e: Any) -> int:
        on = np.zeros(len(e), dtype=bool)
        for ve, vn in vert:  # east as a function of north along the seam
            o = np.argsort(vn)
            on |= (np.abs(e[:, 0] - np.interp(e[:, 1], vn[o], ve[o])) < 0.01) & (
                np.abs(e[:, 3] - np.interp(e[:, 4], vn[o], ve[o])) < 0.01)
        for he, hn in hori:
            o = np.argsort(he)
            on |= (np.abs(e[:, 1] - np.interp(e[:, 0], he[o], hn[o])) < 0.01) & (
                np.abs(e[:, 4] - np.interp(e[:, 3], he[o], hn[o])) < 0.01)
        return int(on.sum())

    mid = len(s) // 2
    return [float(v[0][mid]) for v in vert], [float(h[1][mid]) for h in hori], count


@pytest.mark.shared_data
@pytest.mark.slow
def test_shinjuku_seams_do_not_change_skymasks(shared_data: Path, tmp_path: Path) -> None:
    """United buildings (across seams, and touching roof parts of one height) see what the tiles' pieces see
    (no skymask changes at seams), without their walls along the seams."""
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints

    src = require(shared_data / SHINJUKU)
    m = load_model(src)
    ref = _reference_pieces(src, (m.origin_lat_deg, m.origin_lon_deg), tmp_path)
    assert len(ref.buildings) > len(m.buildings) + 500
    es, ns, on_seams = _seam_lines(m)
    # points 0.5 m and 5 m beside the four inner seams, every 7 m along them
    t = np.arange(-700.0, 700.0, 7.0)
    pts = []
    for e, nn in zip(es, ns, strict=True):
        for off in (0.5, -5.0):
            pts.append(np.column_stack([np.full_like(t, e + off), t]))
            pts.append(np.column_stack([t, np.full_like(t, nn + off)]))
    q = np.concatenate(pts)
    indoor = Footprints(m).indoor(q[:, 0], q[:, 1])
    assert np.array_equal(indoor, Footprints(ref).indoor(q[:, 0], q[:, 1]))
    p = q[~indoor]
    assert len(p) > 400
    el, el_ref = _skymask_el(m, p[:, 0], p[:, 1]), _skymask_el(ref, p[:, 0], p[:, 1])
    # (the seam crossings dropped from the united outlines lie within 1e-7 m of their straight edges)
    assert np.abs(el - el_ref).max() < 1e-4
    # the pieces have walls along the seams (1,378), the united buildings almost none: 27 short ones (0.02 to 2 m)
    # where the two tiles' copies of a roof disagree by a pixel or two
    n_ref, n_m = on_seams(model_edges(ref).edges_m), on_seams(model_edges(m).edges_m)
    assert n_ref > 1000 and n_m < n_ref / 40
