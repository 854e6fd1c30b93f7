"""CityJSON loader: the shared samples (Delft LoD1, Zurich LoD2, Rotterdam, Den Haag, multi-LoD),
geometry templates, CRS forms, and malformed files."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import shapely

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model
from tests.conftest import require


def _cj(shared_data: Path, name: str) -> Path:
    return require(shared_data / "cityjson" / name)


@pytest.mark.shared_data
def test_delft_lod1_prisms_match_measured_height(shared_data: Path) -> None:
    m = load_model([_cj(shared_data, "delft.json")])
    assert len(m.buildings) == 160
    assert all(b.is_prism for b in m.buildings)
    assert m.height_datum == "msl" and m.crs == "EPSG:7415"  # RD New + NAP height
    # 7 zero-area (vertical duplicate) faces are skipped and counted, none silently
    assert m.skipped == {"zero area": 7}
    h = np.array([b.roof_h_m - b.base_h_m for b in m.buildings])
    mh = np.array([float(b.attributes["measuredHeight"]) for b in m.buildings])
    # measuredHeight comes from another survey than the solids: close, not equal (median |Δ| ≈ 0.2 m)
    assert np.median(np.abs(h - mh)) < 0.3 and np.corrcoef(h, mh)[0, 1] > 0.95
    # footprints: the prisms' footprint is the roof polygon (non-empty, metric, plausible sizes)
    areas = np.array([b.footprint.area for b in m.buildings])
    assert areas.min() > 1.0 and areas.max() < 20_000
    x0, y0, x1, y1 = shapely.union_all([b.footprint for b in m.buildings]).bounds
    assert 150 < x1 - x0 < 600 and 100 < y1 - y0 < 400
    # ground points of the model give a TIN terrain near NAP 0 m
    g = m.terrain.height_at(np.array([0.0, 50.0]), np.array([0.0, -20.0]))
    assert np.all(np.abs(g) < 3.0)


@pytest.mark.shared_data
def test_zurich_lod2_meshes(shared_data: Path) -> None:
    m = load_model([_cj(shared_data, "zurich_subset_lod2.json")])
    assert len(m.buildings) == 161  # the BuildingParts carry the geometry
    assert not any(b.is_prism for b in m.buildings)
    assert all(b.attributes["type"] == "BuildingPart" and "parent" in b.attributes for b in m.buildings)
    assert m.crs == "EPSG:2056" and m.height_datum == "unknown"
    n_tri = sum(len(b.mesh_faces) for b in m.buildings)
    assert n_tri > 4000
    for b in m.buildings:
        v, f = b.mesh_vertices_m, b.mesh_faces
        assert v.shape[1] == 3 and f.shape[1] == 3 and f.max() < len(v)
        assert np.all(np.isfinite(v))
        assert b.footprint.area > 0.01  # parts include small dormers and chimneys (0.4 m²)
        assert 380.0 < b.base_h_m < 900.0  # Zurich: lake at 406 m, hills to 870 m above sea level
        # the footprint (GroundSurface) lies under the mesh (roofs may overhang it, not the reverse)
        assert shapely.MultiPoint(v[:, :2]).convex_hull.buffer(0.01).contains(b.footprint)


@pytest.mark.shared_data
@pytest.mark.parametrize(("name", "n"), [("rotterdam_subset.json", 16), ("DH_01_subs.city.json", 9)])
def test_files_without_crs_need_one(shared_data: Path, name: str, n: int) -> None:
    path = _cj(shared_data, name)
    with pytest.raises(ModelError, match=rf"{name}.*declares no CRS.*--crs.*EPSG:28992"):
        load_model([path])
    m = load_model([path], crs="EPSG:28992")
    assert len(m.buildings) == n
    assert all(not b.is_prism for b in m.buildings)  # LoD2
    # Netherlands: the origin falls in the country
    assert 51.0 < m.origin_lat_deg < 53.0 and 3.5 < m.origin_lon_deg < 6.5


@pytest.mark.shared_data
def test_multi_lod_picks_highest_or_requested(shared_data: Path) -> None:
    path = _cj(shared_data, "multi_lod.json")
    hi = load_model([path], crs="EPSG:7415")
    assert len(hi.buildings) == 10 and all(b.attributes["lod"] == "2.2" for b in hi.buildings)
    assert not any(b.is_prism for b in hi.buildings)
    lo = load_model([path], crs="EPSG:7415", lod="1.2")
    assert all(b.attributes["lod"] == "1.2" and b.is_prism for b in lo.buildings)
    mid = load_model([path], crs="EPSG:7415", lod="1.3")
    assert all(b.attributes["lod"] == "1.3" for b in mid.buildings)
    # LoD1.3 blocks have several roof heights: meshes, not prisms
    assert any(not b.is_prism for b in mid.buildings)


def _template_doc(ref_system: str | None = "urn:ogc:def:crs:EPSG::28992") -> dict:
    """Two instances of a 10 m cube template (one scaled ×2 in height), plus a plain LoD1 block."""
    cube = [[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0], [0, 0, 10], [10, 0, 10], [10, 10, 10], [0, 10, 10]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    doc = {
        "type": "CityJSON",
        "version": "1.1",
        "transform": {"scale": [0.01, 0.01, 0.01], "translate": [85000.0, 447000.0, 0.0]},
        "metadata": {"referenceSystem": ref_system} if ref_system else {},
        "geometry-templates": {
            "templates": [{"type": "Solid", "lod": "1", "boundaries": [shell]}],
            "vertices-templates": cube,
        },
        "CityObjects": {
            "t1": {"type": "Building", "geometry": [{"type": "GeometryInstance", "template": 0, "boundaries": [0],
                                                    "transformationMatrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]}]},
            "t2": {"type": "Building", "geometry": [{"type": "GeometryInstance", "template": 0, "boundaries": [1],
                                                    "transformationMatrix": [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1]}]},
            "road": {"type": "Road", "geometry": []},
        },
        # reference points 100 m apart (integers × 0.01 scale), at 2 m height
        "vertices": [[0, 0, 200], [10000, 0, 200]],
    }
    return doc


def test_geometry_templates(tmp_path: Path) -> None:
    p = tmp_path / "tpl.city.json"
    p.write_text(json.dumps(_template_doc()))
    m = load_model([p])
    b = {x.id: x for x in m.buildings}
    assert set(b) == {"t1", "t2"}
    assert b["t1"].is_prism and b["t1"].base_h_m == pytest.approx(2.0) and b["t1"].roof_h_m == pytest.approx(12.0)
    assert b["t2"].roof_h_m == pytest.approx(22.0)
    assert b["t1"].footprint.area == pytest.approx(100.0, rel=1e-3)
    d = np.subtract(b["t2"].footprint.centroid.coords[0], b["t1"].footprint.centroid.coords[0])
    assert np.hypot(*d) == pytest.approx(100.0, rel=1e-3)


def test_true_north_in_a_projected_crs(tmp_path: Path) -> None:
    """An RD-grid-aligned block west of RD's central meridian is turned by the meridian convergence:
    its grid-east edge has the true azimuth pyproj's geodesic gives for that edge (~89.2° at Delft)."""
    from pyproj import Geod, Transformer

    doc = _template_doc("EPSG:28992")
    p = tmp_path / "rd.json"
    p.write_text(json.dumps(doc))
    m = load_model([p])
    t1 = next(b for b in m.buildings if b.id == "t1")
    ring = np.asarray(t1.footprint.exterior.coords)
    e = np.diff(ring, axis=0)
    az = np.degrees(np.arctan2(e[:, 0], e[:, 1])) % 180.0  # edge azimuths, mod 180
    grid_east_az = az[np.argmin(np.abs(az - 90.0))]
    tr = Transformer.from_crs("EPSG:28992", "EPSG:4326", always_xy=True)
    lon1, lat1 = tr.transform(85000.0, 447000.0)
    lon2, lat2 = tr.transform(85010.0, 447000.0)
    expected = Geod(ellps="WGS84").inv(lon1, lat1, lon2, lat2)[0] % 180.0
    assert grid_east_az == pytest.approx(expected, abs=0.005)
    assert abs(expected - 90.0) > 0.5  # the test means something: the convergence is ~0.8° there


def test_no_transform_and_epsg_forms(tmp_path: Path) -> None:
    doc = _template_doc("https://www.opengis.net/def/crs/EPSG/0/7415")
    doc.pop("transform")
    doc["vertices"] = [[85000.0, 447000.0, 2.0], [85100.0, 447000.0, 2.0]]
    p = tmp_path / "plain.json"
    p.write_text(json.dumps(doc))
    m = load_model([p])
    assert m.crs == "EPSG:7415" and m.height_datum == "msl"
    assert {b.id for b in m.buildings} == {"t1", "t2"}


def test_malformed_cityjson(tmp_path: Path) -> None:
    good = json.dumps(_template_doc())
    p = tmp_path / "trunc.city.json"
    p.write_text(good[: len(good) // 2])
    with pytest.raises(ModelError, match=r"trunc\.city\.json: not valid JSON"):
        load_model([p])
    doc = _template_doc()
    doc["CityObjects"]["t1"]["geometry"][0]["template"] = 7
    p2 = tmp_path / "badtpl.city.json"
    p2.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=r"badtpl\.city\.json: CityObject 't1': bad geometry: template 7 does not exist"):
        load_model([p2])
    doc = _template_doc()
    doc["CityObjects"]["b"] = {"type": "Building", "geometry": [{"type": "MultiSurface", "lod": "2", "boundaries": [[[0, 1, 99]]]}]}
    p3 = tmp_path / "badidx.city.json"
    p3.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=r"badidx\.city\.json: CityObject 'b': vertex index 99 out of range"):
        load_model([p3])
    doc = _template_doc()
    doc["CityObjects"]["b"] = {"type": "Building", "geometry": [{"type": "Spline", "lod": "2", "boundaries": []}]}
    p4 = tmp_path / "badtype.city.json"
    p4.write_text(json.dumps(doc))
    with pytest.raises(ModelError, match=r"badtype\.city\.json: CityObject 'b'.*'Spline' is not supported"):
        load_model([p4])


def test_degenerate_surfaces_are_counted(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    doc = _template_doc()
    doc["vertices"] += [[500, 500, 0], [600, 500, 0], [600, 600, 0], [500, 600, 0], [500, 500, 1000], [600, 500, 1000], [550, 500, 0]]
    # a LoD2 MultiSurface: one good roof, one ring with 2 distinct vertices, one collinear (zero-area)
    doc["CityObjects"]["m"] = {
        "type": "Building",
        "geometry": [{"type": "MultiSurface", "lod": "2",
                      "boundaries": [[[2, 3, 4, 5]], [[2, 3, 2]], [[2, 8, 3]], [[6, 7, 3, 2]]],
                      "semantics": {"surfaces": [{"type": "RoofSurface"}, {"type": "WallSurface"}], "values": [0, 1, 1, 1]}}],
    }
    p = tmp_path / "degen.json"
    p.write_text(json.dumps(doc))
    with caplog.at_level(logging.WARNING):
        m = load_model([p])
    assert "m" in {b.id for b in m.buildings}
    assert m.skipped == {"fewer than 3 distinct vertices": 1, "zero area": 1}
    assert any("degen.json: skipped 2" in r.getMessage() for r in caplog.records)


def test_cityjson_lines(tmp_path: Path) -> None:
    """CityJSON Lines: a CityJSON header line, then one CityJSONFeature per line (own vertices)."""
    doc = _template_doc("EPSG:7415")
    header = {k: doc[k] for k in ("type", "version", "transform", "metadata")}
    header["CityObjects"] = {}
    header["vertices"] = []
    cube = [[0, 0, 0], [1000, 0, 0], [1000, 1000, 0], [0, 1000, 0], [0, 0, 1500], [1000, 0, 1500], [1000, 1000, 1500], [0, 1000, 1500]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    lines = [json.dumps(header)]
    for k in range(3):
        verts = [[x + 3000 * k, y, z] for x, y, z in cube]
        lines.append(json.dumps({"type": "CityJSONFeature", "id": f"f{k}", "vertices": verts, "CityObjects": {
            f"f{k}": {"type": "Building", "geometry": [{"type": "Solid", "lod": "1", "boundaries": [shell]}]}}}))
    p = tmp_path / "city.city.jsonl"
    p.write_text("\n".join(lines) + "\n")
    m = load_model([p])
    assert sorted(b.id for b in m.buildings) == ["f0", "f1", "f2"]
    assert all(b.is_prism and b.roof_h_m == pytest.approx(15.0) for b in m.buildings)
