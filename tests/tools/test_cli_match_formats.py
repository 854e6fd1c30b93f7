"""``shadowmatch match -o out.{csv,jsonl,geojson,gpx,kml,nmea,pos}``: the format by extension or ``--format``,
the same fixes in each, and the no-fix reasons grouped in the summary (tools/nofix.py)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from shadowmatch.cli import main
from shadowmatch.core.match.fix import Fix
from shadowmatch.tools.nofix import group_reasons
from tests.support.canyon import LAT0, LON0


@pytest.fixture(scope="module")
def obs(canyon_path: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from shadowmatch.core.geodesy import enu_to_geodetic

    d = tmp_path_factory.mktemp("sim-formats")
    a = enu_to_geodetic(0.0, -15.0, 0.0, LAT0, LON0, 0.0)
    b = enu_to_geodetic(0.0, 15.0, 0.0, LAT0, LON0, 0.0)
    out = d / "obs.jsonl"
    assert main(["simulate", "--archive", str(canyon_path), "--footpaths", f"{float(a[0]):.9f},{float(a[1]):.9f}",
                 f"{float(b[0]):.9f},{float(b[1]):.9f}", "--street-width-m", "20", "--footpath-offset-m", "1.5",
                 "--interval-s", "2", "--seed", "4", "-o", str(out), "--truth", str(d / "truth.csv")]) == 0
    return out


def test_every_format_by_extension_holds_the_same_fixes(canyon_path: Path, obs: Path, tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    import gpxpy
    from pynmeagps import NMEAReader

    base = ["match", "--archive", str(canyon_path), str(obs), "--scheme", "ss33", "--filter", "none"]
    assert main([*base, "-o", str(tmp_path / "f.jsonl")]) == 0
    fixes = [Fix.model_validate_json(x) for x in (tmp_path / "f.jsonl").read_text().splitlines()]
    ok = [f for f in fixes if f.ok]
    assert len(ok) > 5
    for ext in ("csv", "geojson", "gpx", "kml", "nmea", "pos"):
        assert main([*base, "-o", str(tmp_path / f"f.{ext}")]) == 0, ext
        assert f"({ext})" in capsys.readouterr().out
    rows = list(csv.DictReader((tmp_path / "f.csv").read_text().splitlines()))
    assert len(rows) == len(fixes)
    gj = json.loads((tmp_path / "f.geojson").read_text())
    assert sum(f["properties"]["kind"] == "fix" for f in gj["features"]) == len(fixes)
    pts = [p for t in gpxpy.parse((tmp_path / "f.gpx").read_text()).tracks for s in t.segments for p in s.points]
    assert len(pts) == len(ok)
    for p, f in zip(pts, ok, strict=True):
        assert abs(p.latitude - (f.lat_deg or 0)) < 1e-9 and abs(p.longitude - (f.lon_deg or 0)) < 1e-9
    ggas = [NMEAReader.parse(x.encode(), validate=1) for x in (tmp_path / "f.nmea").read_text().splitlines()
            if x.startswith("$GNGGA")]
    assert len(ggas) == len(fixes)
    pos = [x for x in (tmp_path / "f.pos").read_text().splitlines() if not x.startswith("%")]
    assert len(pos) == len(ok)
    assert (tmp_path / "f.kml").read_text().count("<Placemark>") >= len(ok)


def test_format_option_and_stdout(canyon_path: Path, obs: Path, tmp_path: Path,
                                  capsysbinary: pytest.CaptureFixture[bytes]) -> None:
    base = ["match", "--archive", str(canyon_path), str(obs), "--filter", "none"]
    assert main([*base, "-o", str(tmp_path / "track.txt"), "--format", "gpx"]) == 0
    assert (tmp_path / "track.txt").read_text().startswith("<?xml")
    capsysbinary.readouterr()
    assert main([*base, "-o", "-", "--format", "nmea", "-q"]) == 0
    assert capsysbinary.readouterr().out.decode().startswith("$GNGGA")
    assert main([*base, "-o", "-", "-q"]) == 0  # '-' without --format: CSV, as before
    assert capsysbinary.readouterr().out.decode().startswith("utc,")
    assert main([*base, "-o", str(tmp_path / "out.txt")]) == 1  # no format from .txt: a clear error
    assert b"--format" in capsysbinary.readouterr().err


def test_no_fix_reasons_are_grouped() -> None:
    reasons = [f"no candidates within {r:g} m of the initial fix (outside the archive or all indoors)"
               for r in (18.5, 22, 30, 41.25)] + ["no initial fix: needs one"] * 2
    g = group_reasons(reasons)
    assert g == {"no candidates within 18.5–41.25 m of the initial fix (outside the archive or all indoors)": 4,
                 "no initial fix: needs one": 2}
    assert group_reasons(["a 3 b", "a 3 b"]) == {"a 3 b": 2} and group_reasons([None]) == {"no reason given": 1}
