"""Terrain: ESRI ASCII grid DEM, TIN over ground points, and their use by load_model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import ModelError
from shadowmatch.worker.loaders import load_model
from shadowmatch.worker.terrain import PointTerrain, read_ascii_grid, read_dem


def _asc(path: Path, x0: float, y0: float, cell: float, h: np.ndarray, nodata: float | None = None) -> Path:
    head = f"ncols {h.shape[1]}\nnrows {h.shape[0]}\nxllcorner {x0}\nyllcorner {y0}\ncellsize {cell}\n"
    if nodata is not None:
        head += f"NODATA_value {nodata}\n"
    path.write_text(head + "\n".join(" ".join(f"{v:g}" for v in row) for row in h) + "\n")
    return path


def test_point_terrain_tin_and_nearest() -> None:
    pts = np.array([[0, 0, 0.0], [10, 0, 10.0], [0, 10, 0.0], [10, 10, 10.0], [10, 10, 12.0]])
    t = PointTerrain(pts)  # the duplicate (10, 10) is merged to its mean height, 11 m
    assert t.height_at(np.array([5.0]), np.array([0.0]))[0] == pytest.approx(5.0)
    assert t.height_at(np.array([10.0]), np.array([10.0]))[0] == pytest.approx(11.0)
    assert t.height_at(np.array([100.0]), np.array([0.0]))[0] == pytest.approx(10.0)  # outside: nearest
    out = t.height_at(np.zeros((2, 3)), np.zeros((2, 3)))
    assert out.shape == (2, 3)
    one = PointTerrain(np.array([[0.0, 0.0, 7.0]]))
    assert one.height_at(np.array([50.0]), np.array([50.0]))[0] == 7.0
    import pickle

    t2 = pickle.loads(pickle.dumps(t))  # build workers receive the model pickled
    assert t2.height_at(np.array([5.0]), np.array([5.0]))[0] == t.height_at(np.array([5.0]), np.array([5.0]))[0]
    with pytest.raises(ModelError, match="no finite ground points"):
        PointTerrain(np.array([[np.nan, 0.0, 1.0]]))


def test_ascii_grid_bilinear_in_rd(tmp_path: Path) -> None:
    # a plane h = 0.01 * (x - 84900) over RD New, 2 m cells, one no-data cell
    x0, y0, cell = 84900.0, 446900.0, 2.0
    nrows, ncols = 100, 100
    xc = x0 + (np.arange(ncols) + 0.5) * cell
    h = np.tile(0.01 * (xc - 84900.0), (nrows, 1))
    h[50, 50] = -9999
    p = _asc(tmp_path / "dem.asc", x0, y0, cell, h, nodata=-9999)
    (tmp_path / "dem.prj").write_text(__import__("pyproj").CRS.from_epsg(28992).to_wkt())
    g = read_ascii_grid(p)
    assert g.crs.startswith("EPSG:28992") or "Amersfoort" in g.crs
    ring = [[85000, 447000], [85020, 447000], [85020, 447010], [85000, 447010], [85000, 447000]]
    fc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:28992"}},
          "features": [{"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]}, "properties": {"height": 10}}]}
    fp = tmp_path / "b.geojson"
    fp.write_text(json.dumps(fc))
    m = load_model([fp], dem=p)
    b = m.buildings[0]
    # base = lowest terrain under the footprint (x = 85000 -> 1.0 m), roof = median + 10
    assert b.base_h_m == pytest.approx(1.0, abs=0.02)
    assert b.roof_h_m == pytest.approx(10.0 + 1.1, abs=0.02)
    c = b.footprint.centroid
    assert m.terrain.height_at(np.array([c.x]), np.array([c.y]))[0] == pytest.approx(1.1, abs=0.01)


def test_ascii_grid_errors(tmp_path: Path) -> None:
    p = _asc(tmp_path / "a.asc", 0.0, 0.0, 1.0, np.zeros((3, 3)))
    with pytest.raises(ModelError, match=r"a\.asc: no CRS for the ASCII grid"):
        read_ascii_grid(p)
    p.write_text(p.read_text() + "1 2 3\n")
    with pytest.raises(ModelError, match=r"a\.asc: ASCII grid body has 12 values, the header says 3 × 3"):
        read_ascii_grid(p, crs="EPSG:28992")
    with pytest.raises(ModelError, match=r"needs rasterio|does not exist"):
        read_dem(tmp_path / "missing.tif")
    tif = tmp_path / "x.tif"
    tif.write_bytes(b"II*\x00")
    try:
        import rasterio  # noqa: F401
    except ImportError:
        with pytest.raises(ModelError, match=r"x\.tif: reading this DEM needs rasterio"):
            read_dem(tif)
