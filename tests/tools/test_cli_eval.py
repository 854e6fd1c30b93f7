"""The simulate → match → evaluate CLIs on the generated canyon, and the metrics themselves."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.cli import main
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.evaluation.metrics import ErrorSet, error_stats, match_truth, static_truth, street_axes
from shadowmatch.evaluation.tables import FIX_COLUMNS, FixTable, Truth, read_fixes_csv, read_truth_csv
from tests.support.canyon import LAT0, LON0


def _ll(e: float, n: float) -> str:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
    return f"{float(lat):.9f},{float(lon):.9f}"


@pytest.fixture(scope="module")
def sim_files(canyon_path: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("sim")
    obs, truth = d / "obs.jsonl", d / "truth.csv"
    rc = main(["simulate", "--archive", str(canyon_path), "--footpaths", _ll(0.0, -25.0), _ll(0.0, 25.0),
               "--street-width-m", "20", "--footpath-offset-m", "1.5", "--interval-s", "1", "--seed", "2",
               "-o", str(obs), "--truth", str(truth)])
    assert rc == 0
    return obs, truth


def test_simulate_writes_epochs_and_truth(sim_files: tuple[Path, Path]) -> None:
    from shadowmatch.core.obs.obsio import read_jsonl

    obs, truth = sim_files
    eps = read_jsonl(obs)
    t = read_truth_csv(truth)
    assert len(eps) == len(t.t_s) > 50
    assert all(e.fix is not None and len(e.satellites) > 10 for e in eps)
    assert set(t.site.tolist()) == {0, 1} and set(t.side.tolist()) == {-1, 1}
    assert np.all(np.diff(t.t_s) > 0)  # the two walks follow each other in time
    assert np.allclose(t.street_azimuth_deg, 0.0, atol=1e-6)
    tracked = [s.tracked for e in eps for s in e.satellites]
    assert 0.2 < np.mean(tracked) < 0.95  # the canyon blocks some, not all


@pytest.mark.parametrize("extra", [["--scheme", "ss33"], ["--scheme", "prob", "--filter", "grid"],
                                   ["--scheme", "ss32", "--filter", "particle", "--search", "street"]])
def test_match_cli_csv(canyon_path: Path, sim_files: tuple[Path, Path], tmp_path: Path, extra: list[str]) -> None:
    obs, _ = sim_files
    out = tmp_path / "fixes.csv"
    assert main(["match", "--archive", str(canyon_path), str(obs), "-o", str(out), *extra]) == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert tuple(rows[0].keys()) == FIX_COLUMNS
    assert all(r["utc"].endswith("Z") and r["lat_deg"] and r["init_lat_deg"] for r in rows)
    assert {r["quality"] for r in rows} <= {"good", "fair", "poor"}
    t = read_fixes_csv(out)
    assert t.ok.all()


def test_match_cli_no_fix_rows_and_bad_options(canyon_path: Path, tmp_path: Path) -> None:
    from datetime import UTC, datetime

    from shadowmatch.core.obs.observations import Epoch
    from shadowmatch.core.obs.obsio import write_jsonl

    obs = tmp_path / "nofix.jsonl"
    write_jsonl([Epoch(utc=datetime(2024, 1, 1, tzinfo=UTC))], obs)
    out = tmp_path / "o.csv"
    assert main(["match", "--archive", str(canyon_path), str(obs), "-o", str(out)]) == 0
    row = next(csv.DictReader(out.read_text().splitlines()))
    assert row["lat_deg"] == "" and row["lon_deg"] == "" and "initial fix" in row["reason"]
    assert main(["match", "--archive", str(canyon_path), str(obs), "-o", str(out), "--radius-m", "0"]) == 1
    assert main(["match", "--archive", str(canyon_path), str(obs), "-o", str(out), "--score-matrix", "[1,2"]) == 1


def test_evaluate_cli_table_json_plots(canyon_path: Path, sim_files: tuple[Path, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    obs, truth = sim_files
    ests = []
    for s in ("ss33", "ss32"):
        e = tmp_path / f"{s}.csv"
        assert main(["match", "--archive", str(canyon_path), str(obs), "-o", str(e), "--scheme", s]) == 0
        ests.append(str(e))
    js = tmp_path / "m.json"
    pd = tmp_path / "plots"
    capsys.readouterr()
    assert main(["evaluate", "--truth", str(truth), "--est", *ests, "--json", str(js), "--plot-dir", str(pd),
                 "--obs", str(obs), "--archive", str(canyon_path), "--epoch", "10"]) == 0
    printed = capsys.readouterr().out
    assert "conventional" in printed and "ss33" in printed and "ss32" in printed
    m = json.loads(js.read_text())
    assert set(m) == {"conventional", "ss33+smoother", "ss32+smoother"}  # batches are smoothed by default
    for v in m.values():
        assert v["availability"] == 1.0 and v["n_epochs"] > 50
        assert set(v["success_cross"]) == {f"le_{k}m" for k in range(1, 6)}
    # shadow matching beats the conventional fix across the street
    assert m["ss32+smoother"]["cross"]["rms_m"] < m["conventional"]["cross"]["rms_m"]
    for name in ("success_rates.png", "score_map.png", "skyplot.png"):
        p = pd / name
        assert p.exists() and p.read_bytes()[:4] == b"\x89PNG"
    # street from the skymask gives about the same cross-street numbers as the truth column
    js2 = tmp_path / "m2.json"
    assert main(["evaluate", "--truth", str(truth), "--est", ests[0], "--street", "skymask", "--archive",
                 str(canyon_path), "--json", str(js2)]) == 0
    m2 = json.loads(js2.read_text())
    assert m2["ss33+smoother"]["cross"]["rms_m"] == pytest.approx(m["ss33+smoother"]["cross"]["rms_m"], rel=0.15)


def test_metrics_along_cross_decomposition() -> None:
    # truth at the origin; fixes 3 m east and 4 m north; street along azimuth 0 -> cross 3, along 4
    n = 4
    lat, lon, _ = enu_to_geodetic(3.0, 4.0, 0.0, LAT0, LON0, 0.0)
    truth = Truth(np.arange(n, dtype=float), np.full(n, LAT0), np.full(n, LON0), np.zeros(n), np.zeros(n),
                  np.zeros(n, np.int64), np.zeros(n, np.int64))
    es = ErrorSet.compute(truth, np.arange(n), np.full(n, float(lat)), np.full(n, float(lon)), np.zeros(n))
    assert np.allclose(es.cross_m, 3.0, atol=1e-3) and np.allclose(es.along_m, 4.0, atol=1e-3)
    assert np.allclose(es.horizontal_m, 5.0, atol=1e-3)
    es90 = ErrorSet.compute(truth, np.arange(n), np.full(n, float(lat)), np.full(n, float(lon)), np.full(n, 90.0))
    assert np.allclose(es90.cross_m, -4.0, atol=1e-3) and np.allclose(es90.along_m, 3.0, atol=1e-3)
    s = error_stats(es)
    assert s["success_cross"]["le_2m"] == 0.0 and s["success_cross"]["le_3m"] == 1.0
    assert s["horizontal"]["rms_m"] == pytest.approx(5.0, abs=1e-3)


def test_match_truth_tow_and_static() -> None:
    week_ms = 2108 * 604800 * 1000.0
    est = FixTable(np.array([week_ms + 270147e3 + 4, week_ms + 270200e3, week_ms + 271000e3]), np.zeros(3), np.zeros(3),
                   np.zeros(3), np.zeros(3), np.full(3, np.nan), np.zeros(3), [""] * 3, [""] * 3, [""] * 3, [""] * 3)
    truth = Truth(np.array([270147.0, 270200.0]), np.full(2, 22.3), np.full(2, 114.1), np.zeros(2), np.full(2, np.nan),
                  np.zeros(2, np.int64), np.zeros(2, np.int64), tow_only=True)
    ti, ei = match_truth(truth, est)
    assert ti.tolist() == [0, 1] and ei.tolist() == [0, 1]
    st = static_truth(truth, est)
    ti, ei = match_truth(st, est)
    assert ei.tolist() == [0, 1, 2]
    ax = street_axes(truth, ti[:2], est, ei[:2], "given", azimuth_deg=200.0)
    assert np.allclose(ax, 20.0)


@pytest.mark.shared_data
def test_read_tst_truth(shared_data: Path) -> None:
    from tests.conftest import require

    t = read_truth_csv(require(shared_data / "hk_tst" / "static_2020" / "groundTruth_TST.csv"))
    assert t.tow_only and len(t.t_s) > 100
    assert t.lat_deg[0] == pytest.approx(22.299915404) and t.lon_deg[0] == pytest.approx(114.177707462)


@pytest.mark.shared_data
def test_simulate_with_broadcast_ephemeris(canyon_path: Path, shared_data: Path, tmp_path: Path) -> None:
    from tests.conftest import require

    d = shared_data / "hk_tst" / "static_2020"
    nav = [str(require(d / f"hksc155c.20{k}")) for k in ("n", "l", "g")]
    obs, truth = tmp_path / "o.jsonl", tmp_path / "t.csv"
    assert main(["simulate", "--archive", str(canyon_path), "--site", _ll(-8.5, 0.0), "--start", "2020-06-03T03:05:00Z",
                 "--duration-s", "10", "--interval-s", "5", "--nav", *nav, "-o", str(obs), "--truth", str(truth)]) == 0
    from shadowmatch.core.obs.obsio import read_jsonl

    eps = read_jsonl(obs)
    systems = {s.constellation.value for e in eps for s in e.satellites}
    assert {"G", "R", "E"} <= systems
    assert all(0.0 < s.el_deg <= 90.0 for e in eps for s in e.satellites)
