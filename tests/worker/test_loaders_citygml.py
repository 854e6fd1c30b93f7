"""CityGML loader on a small generated CityGML 2.0 document (tests/worker/citygml_fixture.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model
from tests.worker.citygml_fixture import Z0, citygml_document


def _write(tmp_path: Path, text: str, name: str = "city.gml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_lod2_xlinked_solid_part_and_lod_choice(tmp_path: Path) -> None:
    m = load_model([_write(tmp_path, citygml_document())])
    b = {x.id: x for x in m.buildings}
    assert set(b) == {"B1", "B1P", "B2"}
    # B1: LoD2 gabled house through xlink:href -> mesh; footprint from its GroundSurface (20 × 10 m)
    b1 = b["B1"]
    assert not b1.is_prism and b1.attributes["lod"] == "2" and b1.attributes["measuredHeight"] == 16.0
    assert len(b1.mesh_faces) == 16  # ground, 2 roof planes, 2 long walls: 2 triangles each; 2 gables: 3 each
    assert b1.base_h_m == pytest.approx(Z0) and b1.mesh_vertices_m[:, 2].max() == pytest.approx(Z0 + 16.0)
    assert b1.footprint.area == pytest.approx(200.0, rel=1e-3)  # RD scale factor: within 0.1 %
    # its BuildingPart: LoD1 solid written with gml:pos -> a prism 0..30 m, parent named
    p = b["B1P"]
    assert p.is_prism and p.roof_h_m == pytest.approx(Z0 + 30.0) and p.attributes["parent"] == "B1"
    assert p.footprint.area == pytest.approx(100.0, rel=1e-3)
    # the part sits east of the house: adjacent, not overlapping
    assert b1.footprint.intersection(p.footprint).area < 0.05
    # B2 has LoD1 and LoD2: the highest by default, LoD1 (a prism) on request
    assert b["B2"].attributes["lod"] == "2" and not b["B2"].is_prism
    m1 = load_model([_write(tmp_path, citygml_document(), "c1.gml")], lod="1")
    b2 = next(x for x in m1.buildings if x.id == "B2")
    assert b2.is_prism and b2.roof_h_m == pytest.approx(Z0 + 20.0)
    # ground surfaces and bases give the terrain: Z0 everywhere here
    assert np.allclose(m.terrain.height_at(np.array([0.0, 10.0]), np.array([0.0, 5.0])), Z0)


def test_lod0_footprint_with_measured_height(tmp_path: Path) -> None:
    extra = (
        '<cityObjectMember><bldg:Building gml:id="F0"><bldg:measuredHeight uom="m">25</bldg:measuredHeight>'
        "<bldg:lod0FootPrint><gml:MultiSurface><gml:surfaceMember><gml:Polygon><gml:exterior><gml:LinearRing>"
        "<gml:posList>85200 447200 3 85210 447200 3 85210 447210 3 85200 447210 3 85200 447200 3</gml:posList>"
        "</gml:LinearRing></gml:exterior></gml:Polygon></gml:surfaceMember></gml:MultiSurface></bldg:lod0FootPrint>"
        "</bldg:Building></cityObjectMember>"
    )
    m = load_model([_write(tmp_path, citygml_document(body_extra=extra))])
    f0 = next(x for x in m.buildings if x.id == "F0")
    assert f0.is_prism and f0.base_h_m == 3.0 and f0.roof_h_m == 28.0


def test_missing_crs_needs_one(tmp_path: Path) -> None:
    p = _write(tmp_path, citygml_document(srs=None), "nocrs.gml")
    with pytest.raises(ModelError, match=r"nocrs\.gml: the CityGML file declares no CRS.*--crs"):
        load_model([p])
    m = load_model([p], crs="EPSG:28992")
    assert len(m.buildings) == 3


def test_malformed_citygml(tmp_path: Path) -> None:
    doc = citygml_document()
    p = _write(tmp_path, doc[: len(doc) // 2], "trunc.gml")
    with pytest.raises(ModelError, match=r"trunc\.gml: not well-formed XML"):
        load_model([p])
    bad = doc.replace("<gml:posList srsDimension=\"3\">", "<gml:posList srsDimension=\"3\">1 2 ", 1)
    p2 = _write(tmp_path, bad, "dims.gml")
    with pytest.raises(ModelError, match=r"dims\.gml: Building 'B1'.*not a multiple of srsDimension 3"):
        load_model([p2])
    p3 = _write(tmp_path, doc.replace('xlink:href="#w1"', 'xlink:href="#nowhere"'), "href.gml")
    with pytest.raises(ModelError, match=r"href\.gml: Building 'B1': xlink:href '#nowhere' points to no element"):
        load_model([p3])
    p4 = _write(tmp_path, '<?xml version="1.0"?><foo/>', "notcity.gml")
    with pytest.raises(ModelError, match=r"notcity\.gml: root element is <foo>, expected <CityModel>"):
        load_model([p4])


def test_nan_polygon_is_skipped_and_counted(tmp_path: Path) -> None:
    doc = citygml_document()
    # corrupt one wall of B2's LoD2 surfaces with a NaN
    i = doc.index('gml:id="q2"')
    j = doc.index("<gml:posList", i)
    k = doc.index(">", j) + 1
    doc = doc[:k] + "nan " + doc[k + doc[k:].index(" ") + 1:]
    m = load_model([_write(tmp_path, doc, "nan.gml")])
    assert m.skipped == {"NaN or infinite coordinate": 1}
    assert {b.id for b in m.buildings} == {"B1", "B1P", "B2"}
