"""Footprints with heights: GeoJSON (lon/lat and a legacy projected crs member) and GeoPackage."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model


def _sq(lon: float, lat: float, d: float) -> list[list[float]]:
    return [[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]


def _fc(features: list[dict], crs: str | None = None) -> dict:
    doc: dict = {"type": "FeatureCollection", "features": features}
    if crs:
        doc["crs"] = {"type": "name", "properties": {"name": crs}}
    return doc


def _feat(geom: dict, **props: object) -> dict:
    return {"type": "Feature", "geometry": geom, "properties": props}


def test_geojson_heights_levels_min_height_multipolygon(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    feats = [
        _feat({"type": "Polygon", "coordinates": [_sq(114.0, 22.0, 0.0002)]}, height=30, id="h30"),
        _feat({"type": "Polygon", "coordinates": [_sq(114.001, 22.0, 0.0002)]}, **{"building:levels": 5, "id": "lv5"}),
        _feat({"type": "Polygon", "coordinates": [_sq(114.002, 22.0, 0.0002)]}, measuredHeight="42.5 m", min_height=10, id="bridge"),
        _feat({"type": "MultiPolygon", "coordinates": [[_sq(114.003, 22.0, 0.0001)], [_sq(114.0033, 22.0, 0.0001)]]}, height=12, id="mp"),
        _feat({"type": "Polygon", "coordinates": [_sq(114.004, 22.0, 0.0001)]}, name="no height"),
        _feat({"type": "LineString", "coordinates": [[114.0, 22.0], [114.1, 22.1]]}, height=3),
    ]
    p = tmp_path / "fp.geojson"
    p.write_text(json.dumps(_fc(feats)))
    with caplog.at_level(logging.WARNING):
        m = load_model([p], ground_h_m=4.0, storey_h_m=3.5)
    b = {x.id: x for x in m.buildings}
    assert set(b) == {"h30", "lv5", "bridge", "mp"}
    assert b["h30"].base_h_m == 4.0 and b["h30"].roof_h_m == 34.0
    assert b["lv5"].roof_h_m == pytest.approx(4.0 + 5 * 3.5)
    assert b["bridge"].base_h_m == 14.0 and b["bridge"].roof_h_m == pytest.approx(46.5)
    assert b["mp"].footprint.geom_type == "MultiPolygon"
    side_m = 0.0002 * 111320 * np.cos(np.radians(22.0)), 0.0002 * 110_750
    assert b["h30"].footprint.area == pytest.approx(side_m[0] * side_m[1], rel=0.005)
    assert m.skipped == {"no height property (height, measuredHeight, building:levels)": 1, "non-polygon geometry (LineString)": 1}
    assert any("skipped 2" in r.getMessage() for r in caplog.records)


def test_geojson_legacy_crs_member_and_override(tmp_path: Path) -> None:
    ring = [[85000, 447000], [85020, 447000], [85020, 447010], [85000, 447010], [85000, 447000]]
    p = tmp_path / "rd.geojson"
    p.write_text(json.dumps(_fc([_feat({"type": "Polygon", "coordinates": [ring]}, height=9)], "urn:ogc:def:crs:EPSG::28992")))
    m = load_model([p])
    assert m.crs == "EPSG:28992" and 51.9 < m.origin_lat_deg < 52.1
    assert m.buildings[0].footprint.area == pytest.approx(200.0, rel=1e-3)
    # without the member, crs= says it
    p2 = tmp_path / "rd2.json"
    p2.write_text(json.dumps(_fc([_feat({"type": "Polygon", "coordinates": [ring]}, height=9)])))
    m2 = load_model([p2], crs="EPSG:28992")
    assert m2.buildings[0].footprint.area == pytest.approx(200.0, rel=1e-3)


def test_geopackage(tmp_path: Path) -> None:
    pytest.importorskip("pyogrio")
    import shapely

    polys = [shapely.box(85000 + 30 * i, 447000, 85020 + 30 * i, 447015) for i in range(3)]
    p = tmp_path / "fp.gpkg"
    from pyogrio.raw import write  # the raw writer needs no geopandas

    write(
        p, np.array(shapely.to_wkb(polys), dtype=object),
        [np.array([10.0, 20.0, 30.0]), np.array([0, 0, 2], dtype=np.int64)],
        ["height", "building:levels"], geometry_type="Polygon", crs="EPSG:28992", driver="GPKG",
    )
    m = load_model([p], ground_h_m=1.0)
    assert len(m.buildings) == 3 and m.crs == "EPSG:28992"
    assert sorted(b.roof_h_m for b in m.buildings) == [11.0, 21.0, 31.0]  # height wins over levels
    assert all(b.footprint.area == pytest.approx(300.0, rel=1e-3) for b in m.buildings)


def test_malformed_footprints(tmp_path: Path) -> None:
    good = json.dumps(_fc([_feat({"type": "Polygon", "coordinates": [_sq(114.0, 22.0, 0.0002)]}, height=30)]))
    p = tmp_path / "trunc.geojson"
    p.write_text(good[:-7])
    with pytest.raises(ModelError, match=r"trunc\.geojson: not valid JSON"):
        load_model([p])
    p2 = tmp_path / "badh.geojson"
    p2.write_text(good.replace('"height": 30', '"height": "tall"'))
    with pytest.raises(ModelError, match=r"badh\.geojson: feature feature #0: property 'height' = 'tall' is not a number"):
        load_model([p2])
    nan_ring = _sq(114.0, 22.0, 0.0002)
    nan_ring[1][0] = float("nan")
    p3 = tmp_path / "nan.geojson"
    p3.write_text(json.dumps(_fc([_feat({"type": "Polygon", "coordinates": [nan_ring]}, height=30)])))
    with pytest.raises(ModelError, match=r"nan\.geojson: no usable buildings \(1 × NaN or infinite coordinate\)"):
        load_model([p3], origin=(22.0, 114.0))
    p4 = tmp_path / "notgpkg.gpkg"
    p4.write_bytes(b"SQLite format 3\x00garbage")
    with pytest.raises(ModelError, match=r"notgpkg\.gpkg: cannot read it with GDAL/pyogrio"):
        load_model([p4])
