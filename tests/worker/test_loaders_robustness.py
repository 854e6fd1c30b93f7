"""Implausible and pathological model geometry: a clear ModelError or a counted skip, in bounded time."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
import shapely

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model
from shadowmatch.worker.model import Building
from tests.worker.test_loaders_kml import KML_HEAD, KML_TAIL, _square


def _placemark(name: str, coords: str, mode: str = "absolute") -> str:
    return (
        f"<Placemark><name>{name}</name><Polygon><extrude>1</extrude><altitudeMode>{mode}</altitudeMode>"
        f"<outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>"
        "</Polygon></Placemark>"
    )


def _kml(tmp_path: Path, *placemarks: str, name: str = "m.kml") -> Path:
    p = tmp_path / name
    p.write_text(KML_HEAD + "".join(placemarks) + KML_TAIL)
    return p


def test_absurd_roof_heights_are_skipped_and_counted(tmp_path: Path) -> None:
    """Regression: a roof at 1e9 m built "successfully" as open sky and a 2e6 m roof blocked fewer bins
    than a 58 m one: heights beyond any building are a corrupt file, skipped and counted."""
    p = _kml(tmp_path, _placemark("ok", _square(114.0, 22.0, 0.0002, 58)),
             _placemark("sky", _square(114.001, 22.0, 0.0002, 1e9)),
             _placemark("tall", _square(114.002, 22.0, 0.0002, 2e6)),
             _placemark("deep", _square(114.003, 22.0, 0.0002, 30)))
    m = load_model(p, ground_h_m=0.0)
    assert [b.id for b in m.buildings] == ["ok", "deep"]
    assert m.skipped == {"implausible height (outside -1000 to 10000 m)": 2}
    only = _kml(tmp_path, _placemark("sky", _square(114.001, 22.0, 0.0002, 1e9)), name="sky.kml")
    with pytest.raises(ModelError, match=r"sky\.kml: no usable buildings \(1 × implausible height"):
        load_model(only)
    with pytest.raises(ModelError, match="ground height"):
        load_model(p, ground_h_m=1e9)


def test_a_building_object_refuses_implausible_geometry() -> None:
    fp = shapely.box(0, 0, 10, 10)
    assert Building("ok", fp, 2.0, 60.0).is_prism
    for base, roof, foot in ((0.0, 1e9, fp), (0.0, 2e6, fp), (0.0, 2000.0, fp), (0.0, float("nan"), fp),
                             (0.0, 30.0, shapely.box(0, 0, 20_000, 10))):
        with pytest.raises(ModelError, match="building 'x'"):
            Building("x", foot, base, roof)
    v = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 5e6]], dtype=np.float64)
    with pytest.raises(ModelError, match="implausible height"):
        Building("x", fp, 0.0, None, v, np.array([[0, 1, 2]]))


def test_one_corrupt_vertex_does_not_move_the_origin_or_fail_the_file(tmp_path: Path) -> None:
    """A vertex with a wrong digit (22.0 → 82.0 latitude, 114 → 914 longitude) makes its footprint
    implausible or out of range: that building is skipped, the others keep their frame."""
    good = [_placemark(f"b{k}", _square(114.0 + 0.001 * k, 22.0, 0.0002, 30)) for k in range(4)]
    far = _square(114.01, 22.0, 0.0002, 30).replace("22.0002000", "82.0002000", 1)
    bad_lon = _square(114.02, 22.0, 0.0002, 30).replace("114.0202000", "914.0202000", 1)
    bad_lat = _square(114.03, 22.0, 0.0002, 30).replace("22.0002000", "99.0002000", 1)
    ref = load_model(_kml(tmp_path, *good, name="ref.kml"))
    m = load_model(_kml(tmp_path, *good, _placemark("far", far), _placemark("lon", bad_lon),
                        _placemark("lat", bad_lat)))
    assert [b.id for b in m.buildings] == ["b0", "b1", "b2", "b3"]
    assert m.skipped == {"implausible footprint (wider than 10 km)": 1,
                         "coordinate outside the valid lon/lat range": 2}
    assert abs(m.origin_lat_deg - ref.origin_lat_deg) < 1e-3 and abs(m.origin_lon_deg - ref.origin_lon_deg) < 0.02
    only = _kml(tmp_path, _placemark("lat", bad_lat), name="one.kml")
    with pytest.raises(ModelError, match=r"one\.kml: no usable buildings \(1 × coordinate outside"):
        load_model(only)
    wrong = _kml(tmp_path, _placemark("lat", _square(114.03, 99.0, 0.0002, 30)), name="wrongcrs.kml")
    with pytest.raises(ModelError, match=r"5 of 5 vertices .* probably not in that CRS"):
        load_model(wrong)


@pytest.mark.parametrize("shape", ["traced", "random", "spikes"])
def test_pathological_self_intersecting_rings_cost_little(tmp_path: Path, shape: str) -> None:
    """Regression: a KML ring of 10,000 repeated vertices took 41 s in shapely.make_valid (all 10 hangs
    of the fuzzing); its repair cost grows with the square of the vertices. Such rings are now skipped
    and counted after a crossing count bounded by the budget, in well under a second."""
    rng = np.random.default_rng(0)
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=np.float64) * 2e-4
    pts = {"traced": np.tile(sq, (2500, 1)), "random": rng.uniform(0, 3e-4, (3000, 2)),
           "spikes": np.vstack([sq, np.tile(sq[[0, 2]], (2000, 1))])}[shape]
    coords = " ".join(f"{114.0 + x:.8f},{22.0 + y:.8f},30" for x, y in pts)
    p = _kml(tmp_path, _placemark("ok", _square(114.001, 22.0, 0.0002, 30)), _placemark("knot", coords))
    t = time.perf_counter()
    m = load_model(p)
    assert time.perf_counter() - t < 3.0
    assert [b.id for b in m.buildings] == ["ok"]
    assert m.skipped == {"self-intersecting polygon too complex to repair": 1}


def test_a_bowtie_is_still_repaired(tmp_path: Path) -> None:
    bow = "114.0,22.0,30 114.0002,22.0002,30 114.0002,22.0,30 114.0,22.0002,30 114.0,22.0,30"
    m = load_model(_kml(tmp_path, _placemark("bow", bow)))
    (b,) = m.buildings
    assert b.footprint.geom_type == "MultiPolygon" and not m.skipped


def test_deeply_nested_multigeometry_is_skipped(tmp_path: Path) -> None:
    inner = (f"<Polygon><extrude>1</extrude><altitudeMode>absolute</altitudeMode><outerBoundaryIs><LinearRing>"
             f"<coordinates>{_square(114.0, 22.0, 0.0002, 30)}</coordinates></LinearRing></outerBoundaryIs></Polygon>")
    deep = "<MultiGeometry>" * 1500 + inner + "</MultiGeometry>" * 1500
    p = _kml(tmp_path, f"<Placemark><name>deep</name>{deep}</Placemark>",
             _placemark("ok", _square(114.001, 22.0, 0.0002, 30)))
    m = load_model(p)
    assert [b.id for b in m.buildings] == ["ok"] and m.skipped == {"MultiGeometry nested more than 32 deep": 1}


def _cityjson(tmp_path: Path, boundaries: object, vertices: list[list[float]] | None = None) -> Path:
    verts = vertices or [[0, 0, 0], [10000, 0, 0], [10000, 10000, 0], [0, 10000, 0],
                         [0, 0, 12000], [10000, 0, 12000], [10000, 10000, 12000], [0, 10000, 12000]]
    doc = {"type": "CityJSON", "version": "2.0", "transform": {"scale": [0.001] * 3, "translate": [85000, 447000, 0]},
           "metadata": {"referenceSystem": "https://www.opengis.net/def/crs/EPSG/0/7415"},
           "CityObjects": {"b": {"type": "Building", "geometry": [{"type": "MultiSurface", "lod": "2",
                                                                 "boundaries": boundaries}]}},
           "vertices": verts}
    p = tmp_path / "b.city.json"
    p.write_text(json.dumps(doc))
    return p


BOX = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]


@pytest.mark.parametrize("bad", [2**63, 2**64 + 5, 1.5, True, "3", [1, 2]])
def test_cityjson_vertex_indices_that_are_not_indices(tmp_path: Path, bad: object) -> None:
    """Regression: an index above 2**63 raised a raw OverflowError; a float index was truncated silently."""
    b = json.loads(json.dumps(BOX))
    b[1][0][2] = bad
    assert load_model(_cityjson(tmp_path, BOX)).buildings
    with pytest.raises(ModelError, match=r"b\.city\.json: CityObject 'b': .*(vertex ind|out of range)"):
        load_model(_cityjson(tmp_path, b))


def test_cityjson_implausible_vertex_and_ground(tmp_path: Path) -> None:
    verts = [[0, 0, 0], [10000, 0, 0], [10000, 10000, 0], [0, 10000, 0],
             [0, 0, 12000], [10000, 0, 12000], [10000, 10000, 12000], [0, 10000, 12000]]
    spike = [list(v) for v in verts]
    spike[6][2] = 9e12  # 9e9 m after the 1 mm scale
    m_err = pytest.raises(ModelError, match=r"no usable buildings \(1 × implausible height")
    with m_err:
        load_model(_cityjson(tmp_path, BOX, spike))
