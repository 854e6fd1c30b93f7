"""``shadowmatch match --skymask table.csv``: a receiver without a 3D model, matched against its horizon mask
(tools/maskarchive.py); the table round-trips from ``shadowmatch skymask --format csv``."""

from __future__ import annotations

import csv
import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.cli import main
from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.obs.obsio import write_jsonl
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.tools.maskarchive import archive_from_skymask, read_skymask_csv
from tests.support.canyon import LAT0, LON0


def _boundary_at(archive: Path, lat: float, lon: float) -> np.ndarray:
    from shadowmatch.worker.boundary import nearest_boundary

    return np.asarray(nearest_boundary(str(archive), lat, lon)["el_deg"], dtype=float)


@pytest.fixture(scope="module")
def place() -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(8.5, 2.0, 0.0, LAT0, LON0, 0.0)  # the east footpath, 1.5 m off the facade
    return float(lat), float(lon)


@pytest.fixture(scope="module")
def mask_csv(canyon_path: Path, place: tuple[float, float], tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("mask") / "mask.csv"
    assert main(["-q", "skymask", str(canyon_path), "--lat", f"{place[0]:.9f}", "--lon", f"{place[1]:.9f}",
                 "--format", "csv", "-o", str(out)]) == 0
    return out


def test_the_archive_made_from_a_table_has_the_table_at_its_place(mask_csv: Path, place: tuple[float, float],
                                                                  tmp_path: Path) -> None:
    table = read_skymask_csv(mask_csv.read_text())
    assert table.n_az == 360 and table.el_deg.max() > 20
    a = archive_from_skymask(table, *place, tmp_path / "m.pmtiles", extent_m=20.0)
    el = _boundary_at(a, *place)
    assert np.max(np.abs(el - table.el_deg)) < 0.5, np.max(np.abs(el - table.el_deg))
    with ArchiveReader(a) as r:
        assert r.metadata["model_sources"] == ["horizon mask table"] and len(r) >= 1
    # the same mask 40 m away (a mask describes one place: it holds over the whole search area)
    lat2, lon2, _ = enu_to_geodetic(-30.0, 25.0, 0.0, place[0], place[1], 0.0)
    assert np.max(np.abs(_boundary_at(a, float(lat2), float(lon2)) - table.el_deg)) < 0.5
    # distances are optional
    no_dist = "az_deg,el_deg\n" + "".join(f"{(k + 0.5):.1f},{e:.3f}\n" for k, e in enumerate(table.el_deg))
    b = archive_from_skymask(read_skymask_csv(no_dist), *place, tmp_path / "n.pmtiles", extent_m=20.0)
    assert np.max(np.abs(_boundary_at(b, *place) - table.el_deg)) < 0.5


def _epochs(boundary: np.ndarray, lat: float, lon: float, n: int) -> list[Epoch]:
    rng = np.random.default_rng(3)
    out = []
    for i in range(n):
        sats = []
        for j, (az, el) in enumerate([(5, 70), (40, 25), (85, 15), (100, 55), (140, 35), (178, 40), (200, 20),
                                      (235, 60), (265, 12), (290, 30), (320, 45), (355, 20), (60, 80), (250, 75)]):
            blocked = el <= boundary[int(az) % 360]
            sats.append({"constellation": "G", "prn": j + 1, "az_deg": float(az), "el_deg": float(el),
                         "cn0_dbhz": None if blocked else 45.0, "tracked": not blocked})
        de, dn = rng.normal(0, 4, 2)
        la, lo, _ = enu_to_geodetic(float(de), float(dn), 0.0, lat, lon, 0.0)
        out.append(Epoch.model_validate({"utc": datetime(2024, 1, 1, tzinfo=UTC) + timedelta(seconds=i),
                                         "fix": {"lat_deg": float(la), "lon_deg": float(lo), "accuracy_m": 6.0},
                                         "satellites": sats}))
    return out


def test_match_with_a_skymask_table(mask_csv: Path, place: tuple[float, float], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    table = read_skymask_csv(mask_csv.read_text())
    obs = tmp_path / "obs.jsonl"
    write_jsonl(_epochs(table.el_deg, *place, 12), obs)
    out = tmp_path / "fixes.jsonl"
    assert main(["match", "--skymask", str(mask_csv), str(obs), "-o", str(out), "--filter", "none", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    fixes = [Fix.model_validate_json(x) for x in out.read_text().splitlines()]
    assert summary["epochs"] == 12 and summary["fixes"] == len([f for f in fixes if f.ok]) >= 10
    for f in fixes:
        if f.ok:
            e, n, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, place[0], place[1], 0.0)
            assert math.hypot(float(e), float(n)) < 30.0
    # a table read as a mask at a given place; errors say what is wrong
    assert main(["match", "--skymask", str(mask_csv), "--skymask-at", f"{place[0]},{place[1]}", str(obs), "-o",
                 str(tmp_path / "b.csv"), "--filter", "none"]) == 0
    rows = list(csv.DictReader((tmp_path / "b.csv").read_text().splitlines()))
    assert len(rows) == 12
    assert main(["match", str(obs), "-o", str(tmp_path / "c.csv")]) == 1  # neither --archive nor --skymask
    assert "--skymask TABLE.csv" in capsys.readouterr().err
    far = _epochs(table.el_deg, *place, 1) + _epochs(table.el_deg, place[0] + 0.02, place[1], 1)  # 2 km apart
    write_jsonl(far, tmp_path / "far.jsonl")
    assert main(["match", "--skymask", str(mask_csv), str(tmp_path / "far.jsonl"), "-o", str(tmp_path / "d.csv")]) == 1
    assert "one place" in capsys.readouterr().err


def test_bad_tables() -> None:
    with pytest.raises(InputError, match="no elevation column"):
        read_skymask_csv("az_deg,height\n1,2\n")
    with pytest.raises(InputError, match="at least 4"):
        read_skymask_csv("azimuth,elevation\n0,10\n90,10\n")
    with pytest.raises(InputError, match=r"line 3: elevation 95"):
        read_skymask_csv("az,el\n0,1\n10,95\n20,1\n30,1\n")
    with pytest.raises(InputError, match="not numbers"):
        read_skymask_csv("az,el\n0,x\n10,1\n20,1\n30,1\n")
    t = read_skymask_csv("# a comment\nAzimuth,Elevation\n45,10\n135,20\n225,30\n315,40\n", n_az=4)
    assert t.el_deg.tolist() == [10.0, 20.0, 30.0, 40.0] and np.isnan(t.dist_m).all()
