"""The embedded synthetic city: deterministic, with the canyon widths and heights it claims."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, Point

from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.worker.synthetic import Street, SyntheticCity, synthetic_city


def _geometry(c: SyntheticCity) -> list[tuple[str, bytes, float, float]]:
    return [(b.id, shapely.to_wkb(b.footprint), b.base_h_m, float(b.roof_h_m)) for b in c.model.buildings]


def test_deterministic_per_seed() -> None:
    a, b, other = synthetic_city(seed=0), synthetic_city(seed=0), synthetic_city(seed=1)
    assert _geometry(a) == _geometry(b)
    assert [(s.id, s.width_m, s.centreline_m.tobytes()) for s in a.streets] == [
        (s.id, s.width_m, s.centreline_m.tobytes()) for s in b.streets
    ]
    assert _geometry(a) != _geometry(other)


@pytest.mark.parametrize("seed", [0, 1, 7])
def test_widths_heights_and_layout(seed: int) -> None:
    c = synthetic_city(seed=seed)
    model, streets = c  # unpacks as (model, streets)
    assert model is c.model and streets is c.streets
    widths = np.array([s.width_m for s in streets])
    assert widths.min() == 10.0 and widths.max() == 30.0 and np.all((widths >= 10) & (widths <= 30))
    heights = np.array([b.roof_h_m - b.base_h_m for b in model.buildings])
    assert heights.min() == 10.0 and heights.max() == 120.0
    assert all(b.is_prism for b in model.buildings)
    fps = [b.footprint for b in model.buildings]
    city = shapely.union_all(fps)
    x0, y0, x1, y1 = city.bounds
    assert (x1 - x0, y1 - y0) == (pytest.approx(400.0), pytest.approx(400.0))
    # footprints do not overlap
    assert sum(f.area for f in fps) == pytest.approx(city.area, rel=1e-9)
    # some street crossings; EW and NS streets
    assert {s.id[:2] for s in streets} == {"EW", "NS"}
    assert len(c.junctions_m) == sum(s.id.startswith("EW") for s in streets) * sum(s.id.startswith("NS") for s in streets) >= 4
    # one open square without buildings; one plaza with one non-rectangular (octagonal) tower
    assert city.intersection(c.squares[0].buffer(-0.01)).area == 0.0
    in_plaza = [b for b in model.buildings if c.plazas[0].contains(b.footprint)]
    assert len(in_plaza) == 1 and len(in_plaza[0].footprint.exterior.coords) == 9
    assert any(b.attributes.get("kind") == "chamfered corner" for b in model.buildings)


@pytest.mark.parametrize("rotation_deg", [0.0, 17.0])
def test_street_canyons_and_footpaths(rotation_deg: float) -> None:
    c = synthetic_city(seed=3, rotation_deg=rotation_deg)
    fps = shapely.union_all([b.footprint for b in c.model.buildings])
    for s in c.streets:
        assert isinstance(s, Street)
        cl = LineString(s.centreline_m)
        assert s.length_m == pytest.approx(400.0)
        # the street corridor is free of buildings, and walls line it on both sides
        corridor = cl.buffer(s.width_m / 2 - 0.01, cap_style="flat")
        assert fps.intersection(corridor).area < 1e-6
        d = s.centreline_m[1] - s.centreline_m[0]
        az = np.degrees(np.arctan2(d[0], d[1])) % 360.0
        assert az == pytest.approx(s.axis_az_deg)
        # footpaths: parallel to the axis, `footpath_offset_m` from the faces where there are faces
        for side, sign in (("left", -1.0), ("right", 1.0)):
            fp = s.footpaths_m[side]
            off = np.cross(np.append(d / np.linalg.norm(d), 0), np.append(fp[0] - s.centreline_m[0], 0))[2]
            assert off == pytest.approx(-sign * (s.width_m / 2 - s.footpath_offset_m))
            line = LineString(fp)
            dists = [fps.distance(line.interpolate(t, normalized=True)) for t in np.linspace(0.02, 0.98, 97)]
            # most samples face a wall at exactly the offset (junctions and squares are farther)
            assert np.min(dists) == pytest.approx(s.footpath_offset_m, abs=1e-6)
            assert np.mean(np.isclose(dists, s.footpath_offset_m, atol=1e-6)) > 0.4
        # lon/lat polylines are the same points
        e, n, _ = geodetic_to_enu(s.centreline_lonlat[:, 1], s.centreline_lonlat[:, 0], 0.0,
                                  c.model.origin_lat_deg, c.model.origin_lon_deg, 0.0)
        assert np.column_stack([e, n]) == pytest.approx(s.centreline_m, abs=1e-3)
    # junction centres are outside buildings
    assert all(not fps.contains(Point(j)) for j in c.junctions_m)


def test_size_and_bad_arguments() -> None:
    big = synthetic_city(seed=0, size_m=800)
    x0, y0, x1, y1 = shapely.union_all([b.footprint for b in big.model.buildings]).bounds
    assert x1 - x0 == pytest.approx(800.0) and len(big.model.buildings) > 2 * len(synthetic_city().model.buildings)
    with pytest.raises(InputError, match="too small"):
        synthetic_city(size_m=50)
    with pytest.raises(InputError, match="footpath offset"):
        synthetic_city(footpath_offset_m=6.0)
    m = synthetic_city().model
    assert m.height_datum == "msl" and m.terrain.height_at(np.array([1.0]), np.array([2.0]))[0] == 0.0
    assert (m.origin_lat_deg, m.origin_lon_deg) == (22.30, 114.17)


def test_street_width_range_makes_the_dense_district() -> None:
    """``street_width_m`` sets the narrowest and widest street; the default stays 10-30 m (same city)."""
    dense = synthetic_city(seed=0, size_m=400, block_m=60.0, street_width_m=(10.0, 20.0))
    widths = np.array([s.width_m for s in dense.streets])
    assert widths.min() == 10.0 and widths.max() == 20.0
    assert dense.params["street_width_m"] == (10.0, 20.0)
    assert _geometry(synthetic_city(seed=0, street_width_m=(10.0, 30.0))) == _geometry(synthetic_city(seed=0))
    with pytest.raises(InputError, match="street widths"):
        synthetic_city(street_width_m=(20.0, 10.0))
    with pytest.raises(InputError, match="footpath offset"):
        synthetic_city(street_width_m=(6.0, 20.0), footpath_offset_m=3.5)
