"""``shadowmatch skymask --format csv`` (a horizon mask table), ``-q`` quiet for the table, and the hint for a
command of a part that is not installed."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from shadowmatch.cli import _missing_command_hint, main
from tests.support.canyon import LAT0, LON0


def test_skymask_csv_matches_the_json(canyon_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    where = ["skymask", str(canyon_path), "--lat", str(LAT0), "--lon", str(LON0 + 0.00002)]
    assert main([*where, "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    out = tmp_path / "mask.csv"
    assert main([*where, "--format", "csv", "-o", str(out)]) == 0
    rows = list(csv.DictReader(out.read_text().splitlines()))
    assert list(rows[0]) == ["az_deg", "el_deg", "dist_m"] and len(rows) == len(res["az_deg"])
    for r, a, e, d in zip(rows, res["az_deg"], res["el_deg"], res["dist_m"], strict=True):
        assert float(r["az_deg"]) == pytest.approx(a, abs=1e-4) and float(r["el_deg"]) == pytest.approx(e, abs=1e-4)
        assert (r["dist_m"] == "") == (d is None)
    assert max(float(r["el_deg"]) for r in rows) > 20  # the canyon's walls
    capsys.readouterr()
    assert main(["-q", *where, "--format", "csv"]) == 0  # CSV on stdout is data: written with -q too
    cap = capsys.readouterr()
    assert len(list(csv.reader(io.StringIO(cap.out)))) == len(rows) + 1 and cap.err == ""


def test_skymask_quiet_prints_no_table(canyon_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    where = ["skymask", str(canyon_path), "--lat", str(LAT0), "--lon", str(LON0)]
    assert main([*where]) == 0
    assert len(capsys.readouterr().out.splitlines()) > 300
    assert main(["-q", *where]) == 0
    assert capsys.readouterr().out == ""
    assert main([*where, "-q"]) == 0
    assert capsys.readouterr().out == ""


def test_a_missing_command_names_its_part() -> None:
    msg = _missing_command_hint("argument COMMAND: invalid choice: 'match' (choose from 'inspect')")
    assert "pip install shadowmatch-tools" in msg
    assert "shadowmatch-worker" in _missing_command_hint("invalid choice: 'skymask' (choose from 'inspect')")
    assert _missing_command_hint("invalid choice: 'nope' (choose from 'inspect')").endswith("'inspect')")
