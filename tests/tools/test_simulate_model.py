"""``shadowmatch simulate --model`` takes the model flags of ``build``: a model that cannot be read without
one (a CityJSON file without a CRS, a mesh) is refused without it and simulated with it."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from shadowmatch.cli import main
from shadowmatch.core.geodesy import enu_to_geodetic
from tests.conftest import require

DH_LAT0, DH_LON0 = 52.104684664388124, 4.272837352922982
"""The centre of DH_01_subs.city.json's lon/lat bounding box (the model's frame origin) [deg]."""


def _site(e_m: float, n_m: float, lat0: float, lon0: float) -> str:
    lat, lon, _ = enu_to_geodetic(e_m, n_m, 0.0, lat0, lon0, 0.0)
    return f"{float(lat):.9f},{float(lon):.9f}"


def _simulate(tmp_path: Path, capsys: pytest.CaptureFixture[str], model: list[str], site: str) -> tuple[int, str, str]:
    """(exit status, standard output, standard error) of ``simulate --model MODEL… --site SITE --json``."""
    capsys.readouterr()
    rc = main(["simulate", "--model", *model, "--site", site, "--duration-s", "2", "-o", str(tmp_path / "obs.jsonl"),
               "--truth", str(tmp_path / "truth.csv"), "--json"])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.shared_data
@pytest.mark.slow
def test_simulate_a_cityjson_model_that_needs_a_crs(shared_data: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    path = str(require(shared_data / "cityjson" / "DH_01_subs.city.json"))
    site = _site(-40.0, -40.0, DH_LAT0, DH_LON0)  # in the street south-west of the blocks
    rc, _, err = _simulate(tmp_path, capsys, [path], site)
    assert rc == 1 and "declares no CRS" in err and "--crs" in err
    rc, out, err = _simulate(tmp_path, capsys, [path, "--crs", "EPSG:28992"], site)
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["epochs"] == 2 and summary["tracks"] == 1
    assert len((tmp_path / "obs.jsonl").read_text().splitlines()) == 2


@pytest.mark.slow
def test_simulate_a_generated_mesh_with_crs_and_mesh_origin(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trimesh = pytest.importorskip("trimesh")
    box = trimesh.creation.box(extents=(20.0, 10.0, 30.0))
    box.apply_translation((0.0, 0.0, 15.0))
    obj = tmp_path / "block.obj"
    box.export(obj)
    lon0, lat0 = 114.17, 22.30
    site = _site(0.0, 15.0, lat0, lon0)  # 10 m north of the block's north face
    rc, _, err = _simulate(tmp_path, capsys, [str(obj)], site)
    assert rc == 1 and "mesh file has no CRS" in err
    rc, out, err = _simulate(tmp_path, capsys, [str(obj), "--crs", "EPSG:4326", "--mesh-origin", f"{lon0},{lat0},0"], site)
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["epochs"] == 2
    assert 0 < summary["tracked_per_epoch"] <= summary["satellites_per_epoch"]
