"""Grid, tiles, indoor test and frames."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from shadowmatch.core.errors import InputError, ModelError
from shadowmatch.core.geodesy import ecef_to_geodetic, geodetic_to_enu
from shadowmatch.core.tiles.tiling import TileScheme
from shadowmatch.worker.edgesets import model_edges
from shadowmatch.worker.grid import (
    Footprints,
    ecef_to_tile,
    edges_to_ecef,
    edges_to_tile,
    model_to_ecef,
    plan_tiles,
    tile_points,
    tile_points_in_model,
)
from shadowmatch.worker.model import Building, CityModel, ConstantTerrain
from tests.worker.skymask_models import ORIGIN, prism_model


def test_model_to_ecef_is_exact_for_the_loader_frame() -> None:
    lat0, lon0 = ORIGIN
    lat = np.array([lat0, lat0 + 0.03, lat0 - 0.05])
    lon = np.array([lon0, lon0 + 0.02, lon0 - 0.08])
    h = np.array([3.0, 50.0, 120.0])
    e, n, _ = geodetic_to_enu(lat, lon, 0.0, lat0, lon0, 0.0)  # what the loaders store, z = datum height
    la, lo, hh = ecef_to_geodetic(*model_to_ecef(e, n, h, lat0, lon0))
    assert np.allclose(la, lat, atol=1e-10) and np.allclose(lo, lon, atol=1e-10)
    assert np.allclose(hh, h, atol=1e-6)


def test_edges_reach_the_tile_frame_exactly() -> None:
    model = prism_model()
    scheme, tiles = plan_tiles(model, 1.0)
    es = model_edges(model)
    et = edges_to_tile(edges_to_ecef(es, *ORIGIN), scheme, tiles[0])
    lon_c, lat_c = scheme.tile_center(tiles[0])
    # Independent path: model -> lon/lat/h -> tile ENU.
    x, y, z = model_to_ecef(es.edges_m[:, 0], es.edges_m[:, 1], es.edges_m[:, 2], *ORIGIN)
    la, lo, hh = ecef_to_geodetic(x, y, z)
    e, n, u = geodetic_to_enu(la, lo, hh, lat_c, lon_c, 0.0)
    assert np.allclose(et.edges_m[:, :3], np.column_stack([e, n, u]), atol=1e-6)
    # Roofs stay (nearly) flat and at their height: curvature over < 200 m is millimetres.
    assert np.allclose(et.edges_m[:, 2], es.edges_m[:, 2], atol=0.01)


def test_plan_tiles_covers_footprints_only() -> None:
    fp_a = shapely.box(-20, -20, 20, 20)
    fp_b = shapely.box(600, 0, 620, 20)  # a second cluster 600 m east
    model = CityModel(
        ORIGIN[0], ORIGIN[1],
        [Building("a", fp_a, 0.0, 30.0), Building("b", fp_b, 0.0, 30.0)],
        terrain=ConstantTerrain(0.0),
    )
    scheme, tiles = plan_tiles(model, 1.0, margin_m=10.0)
    assert scheme.points_per_side >= 60 and abs(scheme.spacing_m(tiles[0])[0] - 1.0) < 0.05
    fps = Footprints(model)
    from shadowmatch.worker.grid import _tile_polygon_model

    for t in tiles:
        poly = _tile_polygon_model(scheme, t, *ORIGIN)
        assert len(fps.near(poly, 10.0)) > 0
    # The 560 m gap between the clusters holds no tiles: about 4 tiles around each cluster.
    assert len(tiles) <= 12
    full = scheme.tiles_for_bbox(*_lonlat_bbox(scheme, tiles))
    assert len(full) > 2 * len(tiles)
    # bbox restriction: only tiles intersecting the box around building a
    lat, lon = ORIGIN
    sub = plan_tiles(model, 1.0, margin_m=10.0, bbox=(lon - 0.0001, lat - 0.0001, lon + 0.0001, lat + 0.0001))[1]
    assert 1 <= len(sub) <= 4 and set(sub) <= set(tiles)


def _lonlat_bbox(scheme: TileScheme, tiles):
    b = [scheme.tile_bounds(t) for t in tiles]
    return min(x[0] for x in b) + 1e-7, min(x[1] for x in b) + 1e-7, max(x[2] for x in b) - 1e-7, max(x[3] for x in b) - 1e-7


def test_tile_points_indoor_and_heights() -> None:
    model = prism_model(ground_h_m=2.0)
    scheme, tiles = plan_tiles(model, 1.0)
    fps = Footprints(model)
    union = shapely.union_all(fps.geoms)
    n_in = 0
    for t in tiles:
        tp = tile_points(model, scheme, t, height_m=1.7, footprints=fps)
        _, _, me, mn = tile_points_in_model(scheme, t, *ORIGIN)
        expect_in = shapely.contains_xy(union, me, mn)
        assert np.array_equal(~tp.outdoor, expect_in)
        n_in += int(expect_in.sum())
        assert np.allclose(tp.ground_h_m, 2.0) and np.allclose(tp.z_m, 3.7)
        assert np.array_equal(tp.east_m, scheme.point_enu(t)[0])
    assert n_in > 1000


def test_tile_points_rejects_bad_height() -> None:
    model = prism_model()
    scheme, tiles = plan_tiles(model, 1.0)
    with pytest.raises(InputError, match="height above ground"):
        tile_points(model, scheme, tiles[0], height_m=float("nan"))


def test_empty_model_and_bad_bbox() -> None:
    with pytest.raises(ModelError, match="no building footprints"):
        plan_tiles(CityModel(ORIGIN[0], ORIGIN[1], []), 1.0)
    with pytest.raises(InputError, match="does not overlap"):
        plan_tiles(prism_model(), 1.0, bbox=(0.0, 0.0, 1.0, 1.0))


def test_ecef_to_tile_centre_is_origin() -> None:
    scheme = TileScheme.for_spacing(1.0, ORIGIN[0])
    tile, _ = scheme.nearest_point(ORIGIN[1], ORIGIN[0])
    lon_c, lat_c = scheme.tile_center(tile)
    from shadowmatch.core.geodesy import geodetic_to_ecef

    e, n, u = ecef_to_tile(*geodetic_to_ecef(lat_c, lon_c, 5.0), scheme, tile)
    assert abs(float(e)) < 1e-6 and abs(float(n)) < 1e-6 and abs(float(u) - 5.0) < 1e-6
