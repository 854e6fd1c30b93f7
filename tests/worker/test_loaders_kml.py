"""KML/KMZ loader: the real TST and Kowloon Bay models, generated edge cases and malformed files."""

from __future__ import annotations

import logging
import zipfile
from pathlib import Path

import numpy as np
import pytest
import shapely

from shadowmatch.core.errors import ModelError
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.worker.loaders import load_model
from tests.conftest import require

pytestmark = pytest.mark.shared_data


def _tst(shared_data: Path) -> Path:
    return require(shared_data / "hk_tst" / "model" / "demo_HK_TST_fix.kml")


def test_tst_model_counts_heights_and_extent(shared_data: Path) -> None:
    m = load_model([_tst(shared_data)])
    assert len(m.buildings) == 39
    assert all(b.is_prism for b in m.buildings)
    roofs = np.array([b.roof_h_m for b in m.buildings])
    assert roofs.min() == pytest.approx(18.0) and roofs.max() == pytest.approx(118.0)
    assert np.median(roofs) == pytest.approx(51.0)
    assert m.height_datum == "msl"
    assert m.skipped == {}
    # extent ≈ 402 m × 546 m, origin at the centre of the lon/lat bbox (114.1763–114.1802 E, 22.2974–22.3023 N)
    x0, y0, x1, y1 = shapely.union_all([b.footprint for b in m.buildings]).bounds
    assert x1 - x0 == pytest.approx(402, abs=5) and y1 - y0 == pytest.approx(546, abs=5)
    assert abs(x0 + x1) < 1.0 and abs(y0 + y1) < 1.0
    assert 22.2974 < m.origin_lat_deg < 22.3023 and 114.1763 < m.origin_lon_deg < 114.1802
    # base = the default flat ground, stated in the notes
    assert all(b.base_h_m == 0.0 for b in m.buildings)
    assert any("flat ground at 0 m" in n for n in m.notes)


def test_tst_vertices_round_trip_to_lonlat(shared_data: Path) -> None:
    """A footprint vertex maps back to the file's lon/lat within 1 mm (frame and origin consistent)."""
    path = _tst(shared_data)
    m = load_model([path])
    b = next(b for b in m.buildings if b.id == "b17")
    e, n = np.asarray(b.footprint.exterior.coords)[0]
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, m.origin_lat_deg, m.origin_lon_deg, 0.0)
    text = path.read_text()
    coords = text[text.index("<name>b17</name>"):].split("<coordinates>")[1].split()[0].split(",")
    exp_lon, exp_lat = float(coords[0]), float(coords[1])
    # shapely may start the ring at another vertex: compare against all of the building's vertices
    ring = np.asarray(b.footprint.exterior.coords)
    lat_all, lon_all, _ = enu_to_geodetic(ring[:, 0], ring[:, 1], 0.0, m.origin_lat_deg, m.origin_lon_deg, 0.0)
    d_m = np.hypot((lon_all - exp_lon) * 111320 * np.cos(np.radians(exp_lat)), (lat_all - exp_lat) * 110574)
    assert d_m.min() < 1e-3
    assert np.isfinite(lat) and np.isfinite(lon)


def test_ground_height_argument_sets_bases(shared_data: Path) -> None:
    m = load_model([_tst(shared_data)], ground_h_m=3.0)
    assert all(b.base_h_m == 3.0 for b in m.buildings)
    assert float(m.terrain.height_at(np.array([0.0]), np.array([0.0]))[0]) == 3.0


def test_kowloon_bay_closes_the_open_ring_with_a_warning(shared_data: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = require(shared_data / "hk_tst" / "model" / "Kowloon_bay.kml")
    with caplog.at_level(logging.WARNING):
        m = load_model([path])
    assert len(m.buildings) == 12
    assert any("d2" in r.getMessage() and "not closed" in r.getMessage() for r in caplog.records)
    assert any("open LineString closed" in n for n in m.notes)


def test_kmz_gives_the_same_model(shared_data: Path, tmp_path: Path) -> None:
    kmz = tmp_path / "tst.kmz"
    with zipfile.ZipFile(kmz, "w") as z:
        z.write(_tst(shared_data), "doc.kml")
    a = load_model([_tst(shared_data)])
    b = load_model([kmz])
    assert [x.id for x in a.buildings] == [x.id for x in b.buildings]
    assert all(x.footprint.equals_exact(y.footprint, 1e-9) for x, y in zip(a.buildings, b.buildings, strict=True))


def test_merging_two_files_uses_one_frame(shared_data: Path) -> None:
    tst = _tst(shared_data)
    kb = require(shared_data / "hk_tst" / "model" / "Kowloon_bay.kml")
    m = load_model([tst, kb])
    assert len(m.buildings) == 39 + 12
    assert len({b.id for b in m.buildings}) == len(m.buildings)
    # Kowloon Bay lies ~3.5 km east-northeast of TST
    kb_b = [b for b in m.buildings if b.attributes["source"] == "Kowloon_bay.kml"]
    c = np.mean([b.footprint.centroid.coords[0] for b in kb_b], axis=0)
    t = np.mean([b.footprint.centroid.coords[0] for b in m.buildings if b.attributes["source"] != "Kowloon_bay.kml"], axis=0)
    assert 3000 < c[0] - t[0] < 4000 and 1500 < c[1] - t[1] < 3000


KML_HEAD = '<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
KML_TAIL = "</Document></kml>"


def _square(lon: float, lat: float, d: float, alt: float) -> str:
    pts = [(lon, lat), (lon + d, lat), (lon + d, lat + d), (lon, lat + d), (lon, lat)]
    return " ".join(f"{x:.7f},{y:.7f},{alt}" for x, y in pts)


def test_polygons_holes_multigeometry_and_modes(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    doc = (
        KML_HEAD
        # a courtyard block: Polygon with an inner ring, absolute 40 m
        + "<Placemark><name>court</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode>"
        f"<outerBoundaryIs><LinearRing><coordinates>{_square(114.0, 22.0, 0.0005, 40)}</coordinates></LinearRing></outerBoundaryIs>"
        f"<innerBoundaryIs><LinearRing><coordinates>{_square(114.0002, 22.0002, 0.0001, 40)}</coordinates></LinearRing></innerBoundaryIs>"
        "</Polygon></Placemark>"
        # MultiGeometry: two polygons, same roof -> one building; a third at another roof -> second building
        + "<Placemark><name>multi</name><MultiGeometry>"
        + "".join(
            f"<Polygon><extrude>1</extrude><altitudeMode>{m}</altitudeMode><outerBoundaryIs><LinearRing><coordinates>"
            f"{_square(114.001 + k * 0.0003, 22.0, 0.0002, a)}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
            for k, (m, a) in enumerate([("absolute", 30), ("absolute", 30), ("relativeToGround", 12)])
        )
        + "</MultiGeometry></Placemark>"
        # not extruded, clamped, a point: skipped and counted
        + f"<Placemark><name>flat</name><Polygon><altitudeMode>absolute</altitudeMode><outerBoundaryIs><LinearRing><coordinates>{_square(114.002, 22.001, 0.0001, 9)}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        + f"<Placemark><name>clamped</name><Polygon><extrude>1</extrude><outerBoundaryIs><LinearRing><coordinates>{_square(114.002, 22.002, 0.0001, 9)}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        + "<Placemark><name>pin</name><Point><coordinates>114.0,22.0,0</coordinates></Point></Placemark>"
        # degenerate: two distinct vertices only
        + "<Placemark><name>sliver</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode><outerBoundaryIs><LinearRing>"
        "<coordinates>114.0,22.0,5 114.0001,22.0,5 114.0,22.0,5</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        + KML_TAIL
    )
    p = tmp_path / "cases.kml"
    p.write_text(doc)
    with caplog.at_level(logging.WARNING):
        m = load_model([p], ground_h_m=2.0)
    ids = sorted(b.id for b in m.buildings)
    assert ids == ["court", "multi", "multi/1"]
    court = next(b for b in m.buildings if b.id == "court")
    assert len(court.footprint.interiors) == 1
    side = 0.0005 * 111320 * np.cos(np.radians(22.0))
    assert court.footprint.area == pytest.approx(side * 0.0005 * 110_750 - (side / 5) * 0.0001 * 110_750, rel=0.01)
    assert court.roof_h_m == 40.0 and court.base_h_m == 2.0
    multi = next(b for b in m.buildings if b.id == "multi")
    assert multi.footprint.geom_type == "MultiPolygon" and multi.roof_h_m == 30.0
    rel = next(b for b in m.buildings if b.id == "multi/1")
    assert rel.roof_h_m == pytest.approx(14.0)  # 12 m above the 2 m ground
    assert m.skipped == {
        "polygon not extruded (extrude=0: no volume)": 1,
        "altitudeMode clampToGround carries no roof height": 1,
        "non-polygon geometry (Point)": 1,
        "fewer than 3 distinct vertices": 1,
    }
    warn = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warn) == 1 and "skipped 4" in warn[0] and "sliver" in warn[0]


def test_malformed_xml_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.kml"
    p.write_text(KML_HEAD + "<Placemark><name>x</name><Polygon>")
    with pytest.raises(ModelError, match=r"broken\.kml.*not well-formed"):
        load_model([p])


def test_non_numeric_coordinates_name_the_feature(tmp_path: Path) -> None:
    p = tmp_path / "bad.kml"
    p.write_text(
        KML_HEAD + "<Placemark><name>tower9</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode>"
        "<outerBoundaryIs><LinearRing><coordinates>114.0,22.0,5 abc,22.1,5 114.1,22.1,5</coordinates>"
        "</LinearRing></outerBoundaryIs></Polygon></Placemark>" + KML_TAIL
    )
    with pytest.raises(ModelError, match=r"bad\.kml: feature Placemark 'tower9'.*not numeric"):
        load_model([p])


def test_only_nan_polygons_is_an_error_listing_what_was_skipped(tmp_path: Path) -> None:
    p = tmp_path / "nan.kml"
    p.write_text(
        KML_HEAD + "<Placemark><name>n</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode>"
        "<outerBoundaryIs><LinearRing><coordinates>114.0,22.0,5 nan,22.0001,5 114.0001,22.0001,5 114.0,22.0,5</coordinates>"
        "</LinearRing></outerBoundaryIs></Polygon></Placemark>"
        f"<Placemark><name>ok</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode><outerBoundaryIs><LinearRing><coordinates>{_square(114.0, 22.0, 0.0001, 9)}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>"
        + KML_TAIL
    )
    m = load_model([p])
    assert [b.id for b in m.buildings] == ["ok"] and m.skipped == {"NaN or infinite coordinate": 1}
    p2 = tmp_path / "allnan.kml"
    p2.write_text(
        KML_HEAD + "<Placemark><name>n</name><Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode>"
        "<outerBoundaryIs><LinearRing><coordinates>114.0,22.0,5 nan,22.0001,5 114.0001,22.0001,5 114.0,22.0,5</coordinates>"
        "</LinearRing></outerBoundaryIs></Polygon></Placemark>" + KML_TAIL
    )
    with pytest.raises(ModelError, match=r"allnan\.kml: no usable buildings \(1 × NaN"):
        load_model([p2], origin=(22.0, 114.0))


def test_missing_file_and_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(ModelError, match="does not exist"):
        load_model([tmp_path / "nope.kml"])
    p = tmp_path / "x.dat"
    p.write_bytes(b"\x00\x01binary")
    with pytest.raises(ModelError, match=r"x\.dat: unknown model format.*valid: KML"):
        load_model([p])
