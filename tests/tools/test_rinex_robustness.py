"""RINEX observation records that are corrupt or padded: checked, skipped and counted, never misread."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.rinexobs import read_obs
from shadowmatch.core.obs.observations import ReadStats
from shadowmatch.core.obs.obsio import read_observations
from shadowmatch.core.obs.readers.rinex import rinex_epochs
from tests.conftest import require
from tests.support.datafiles import DATA
from tests.support.fuzzing import _rinex3_epochs

TST = DATA / "hk_tst" / "static_2020"
GEO = DATA / "rinex" / "georinex"


def _tst(tmp_path: Path, n: int = 8) -> tuple[list[str], list[Path]]:
    obs = require(TST / "2020_06_03_TST_03.obs")
    navs = [require(TST / f"hksc155c.20{s}") for s in "nglb"]
    text = _rinex3_epochs(obs.read_bytes(), n).decode("latin-1")
    return text.splitlines(keepends=True), navs


def _write(tmp_path: Path, name: str, lines: list[str]) -> Path:
    p = tmp_path / name
    p.write_text("".join(lines), encoding="latin-1")
    return p


def _epoch_lines(lines: list[str]) -> list[int]:
    return [i for i, ln in enumerate(lines) if ln.startswith(">")]


@pytest.mark.parametrize("delta", [+1, +5, +25, -1])
def test_v3_corrupted_satellite_count_skips_that_epoch_only(tmp_path: Path, delta: int) -> None:
    """Regression: the satellite count of a '>' line was trusted, so a larger count pulled the next
    epoch's lines (and its PRNs a second time, with pseudoranges of another instant) into this epoch and
    lost the next one; a smaller one dropped satellites silently."""
    lines, navs = _tst(tmp_path)
    ref = read_obs(_write(tmp_path, "ref.obs", lines))
    k = _epoch_lines(lines)[3]
    n = int(lines[k][32:35])
    lines[k] = lines[k][:32] + f"{n + delta:3d}" + lines[k][35:]
    p = _write(tmp_path, "bad.obs", lines)
    obs = read_obs(p)
    assert obs.n_epochs == ref.n_epochs - 1
    assert obs.skipped == {"sat_count_mismatch": 1 + n}
    assert np.array_equal(np.delete(ref.t_gps_s, 3), obs.t_gps_s)  # every other epoch intact
    for sl in obs.epoch_slices():
        ids = list(zip(obs.sys[sl], obs.prn[sl], strict=True))
        assert len(ids) == len(set(ids))  # no duplicate satellites in an epoch
    st = ReadStats()
    eps = rinex_epochs(p, navs, stats=st)
    assert len(eps) == ref.n_epochs - 1 and st.skipped["sat_count_mismatch"] == 1 + n


def test_v3_duplicate_and_malformed_satellite_lines(tmp_path: Path) -> None:
    lines, _ = _tst(tmp_path)
    e = _epoch_lines(lines)
    dup = list(lines)
    dup[e[2] + 2] = dup[e[2] + 1]  # the same satellite twice (count unchanged)
    obs = read_obs(_write(tmp_path, "dup.obs", dup))
    assert obs.skipped == {"duplicate_satellite": 1 + int(lines[e[2]][32:35])}
    bad = list(lines)
    bad[e[4] + 1] = "#" + bad[e[4] + 1][1:]  # not a satellite line
    obs = read_obs(_write(tmp_path, "bad.obs", bad))
    assert set(obs.skipped) == {"bad_satellite_line"} and obs.n_epochs == 7


def test_v2_corrupted_satellite_count_resyncs(tmp_path: Path) -> None:
    src = require(GEO / "14601736.18o")
    lines = src.read_text(encoding="latin-1").splitlines(keepends=True)
    ref = read_obs(src)
    k = next(i for i, ln in enumerate(lines) if ln.startswith(" 18  6 22  6 17 45"))
    lines[k] = lines[k][:29] + " 14" + lines[k][32:]  # lists 13 satellites
    obs = read_obs(_write(tmp_path, "bad.18o", lines))
    assert obs.n_epochs == ref.n_epochs - 1 and obs.skipped.get("sat_count_mismatch") == 1
    assert np.array_equal(obs.t_gps_s, ref.t_gps_s[[0, 2]])
    lines[k] = lines[k][:29] + " 12" + lines[k][32:]  # one more listed than counted: its continuation line
    obs = read_obs(_write(tmp_path, "bad2.18o", lines))  # is read as observations, which then do not line up
    assert obs.n_epochs == ref.n_epochs - 1 and obs.skipped == {"misaligned_record": 1}


@pytest.mark.parametrize("pad", ["double", "leading", "between"])
def test_blank_line_padded_files_read_the_same(tmp_path: Path, pad: str) -> None:
    """Regression: a blank-line-padded RINEX 2 file lost every record and then got an error blaming the
    navigation file ('no ephemeris for the observed systems  (navigation has G)')."""
    obs_p, nav_p = require(GEO / "14601736.18o"), require(GEO / "14601736.18n")
    data = obs_p.read_bytes()
    if pad == "double":
        padded = data.replace(b"\r\n", b"\r\n\r\n")
    elif pad == "leading":
        padded = b"\r\n\r\n" + data
    else:
        padded = data.replace(b"\r\n 18  6 22", b"\r\n\r\n\r\n 18  6 22")
    p = tmp_path / "padded.18o"
    p.write_bytes(padded)
    ref = read_observations([obs_p], nav=[nav_p])
    got = read_observations([p], nav=[nav_p])
    assert [e.utc for e in got] == [e.utc for e in ref]
    assert [e.fix for e in got] == [e.fix for e in ref]


def test_no_usable_observation_blames_the_observation_file(tmp_path: Path) -> None:
    obs_p, nav_p = require(GEO / "14601736.18o"), require(GEO / "14601736.18n")
    lines = obs_p.read_text(encoding="latin-1").splitlines(keepends=True)
    body = [ln if ln.startswith(" 18 ") or "COMMENT" in ln or i < 40 else "\r\n" for i, ln in enumerate(lines)]
    p = _write(tmp_path, "empty.18o", body)
    with pytest.raises(ObservationError) as ei:
        read_observations([p], nav=[nav_p])
    msg = str(ei.value)
    assert "empty.18o" in msg and "navigation" not in msg
