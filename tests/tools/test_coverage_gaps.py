"""The whole real Tsim Sha Tsui drive with ``shadowmatch match``'s defaults (no height option): it leaves the
archive twice and comes back; every epoch's fix is checked against its own conventional fix (no truth needed)
and, on the 117 epochs with truth, against the truth. Skips without ../shared/data."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.calibration import calibrate
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import MatchConfig, match_epochs
from shadowmatch.core.match.street import StreetFrame
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import ArchiveReader
from tests.tools.test_real_streets import _truth_velocity

# when the car is outside the archive (single-epoch matching has no candidates), UTC
GAPS = (("13:00:42", "13:01:17"), ("13:02:24", "13:03:39"))


def _dist_m(e: Epoch, f: Fix) -> float:
    assert e.fix is not None and f.lat_deg is not None and f.lon_deg is not None
    de, dn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, e.fix.lat_deg, e.fix.lon_deg, 0.0)
    return math.hypot(float(de), float(dn))


def _cross_m(drive: dict, fixes: list[Fix]) -> tuple[np.ndarray, np.ndarray]:
    """Cross-street errors (across the direction of travel) and whether the 95 % radius holds the truth, on
    the epochs with truth."""
    gt, idx = drive["gt"], drive["idx"]
    ve, vn = _truth_velocity(gt)
    mv = np.flatnonzero(np.hypot(ve, vn) > 0.3)
    heading = np.degrees(np.arctan2(ve, vn))
    cross, holds = [], []
    for k, j in enumerate(idx):
        f = fixes[j]
        de, dn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, gt[k, 2], gt[k, 3], 0.0)
        cross.append(float(StreetFrame(float(heading[mv[np.argmin(np.abs(mv - k))]])).to_along_across(
            float(de), float(dn))[1]))
        holds.append(math.hypot(float(de), float(dn)) <= (f.radius95_m or 0.0))
    return np.abs(np.array(cross)), np.array(holds)


@pytest.fixture(scope="module")
def default_fixes(drive: dict, tst_archive: ArchiveReader) -> list[Fix]:
    return match_epochs(drive["epochs"], tst_archive, MatchConfig())


@pytest.mark.slow
@pytest.mark.shared_data
def test_the_drive_is_never_confidently_wrong(drive: dict, tst_archive: ArchiveReader,
                                              default_fixes: list[Fix]) -> None:
    """No good or fair fix lies more than 100 m from its own conventional fix (before: 401 of 946); while the
    car is outside the archive every fix is its conventional fix, flagged so; inside, ≥ 95 % of the epochs have
    a shadow-matching fix."""
    eps = drive["epochs"]
    far = [k for k, (e, f) in enumerate(zip(eps, default_fixes, strict=True))
           if f.quality in ("good", "fair") and e.fix is not None and _dist_m(e, f) > 100.0]
    assert far == [], far
    for a, b in GAPS:
        gap = [f for e, f in zip(eps, default_fixes, strict=True) if a <= e.utc.strftime("%H:%M:%S") <= b]
        assert len(gap) > 30
        assert all(f.quality == "conventional" and "coverage" in (f.reason or "") for f in gap if f.ok)
    scheme = tst_archive.scheme
    inside = [f for e, f in zip(eps, default_fixes, strict=True)
              if e.fix is not None and scheme.nearest_point(e.fix.lon_deg, e.fix.lat_deg)[0] in tst_archive]
    shadow = sum(f.quality in ("good", "fair", "poor") for f in inside)
    assert shadow >= 0.95 * len(inside), (shadow, len(inside))


@pytest.mark.slow
@pytest.mark.shared_data
def test_the_drive_keeps_its_accuracy_where_there_is_truth(drive: dict, default_fixes: list[Fix]) -> None:
    """The 117 epochs with truth, inside the archive: cross-street RMS ≤ 1.7 m, all within 5 m across, and the
    95 % radius holds the truth in at least 93 % (measured: 1.52 m, 100 %, 96.6 %)."""
    cross, holds = _cross_m(drive, default_fixes)
    assert all(default_fixes[j].quality in ("good", "fair", "poor") for j in drive["idx"])
    assert float(np.sqrt(np.mean(cross**2))) <= 1.7
    assert np.all(cross <= 5.0)
    assert np.mean(holds) >= 0.93


@pytest.mark.slow
@pytest.mark.shared_data
def test_the_real_time_grid_filter_is_within_1_3x_of_the_smoother(drive: dict, tst_archive: ArchiveReader,
                                                                  default_fixes: list[Fix]) -> None:
    grid = match_epochs(drive["epochs"], tst_archive, MatchConfig(filter="grid"))
    eps = drive["epochs"]
    assert not [k for k, (e, f) in enumerate(zip(eps, grid, strict=True))
                if f.quality in ("good", "fair") and e.fix is not None and _dist_m(e, f) > 100.0]
    c_grid, _ = _cross_m(drive, grid)
    c_smooth, _ = _cross_m(drive, default_fixes)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert rms(c_grid) <= 1.3 * rms(c_smooth), (rms(c_grid), rms(c_smooth))


@pytest.mark.slow
@pytest.mark.shared_data
def test_the_height_offset_is_estimated_from_the_data(drive: dict, tst_archive: ArchiveReader,
                                                      default_fixes: list[Fix],
                                                      caplog: pytest.LogCaptureFixture) -> None:
    """Whatever the prior (the archive's MSL datum: the geoid, −2.1 m; or a datum 37 m off, as if the model were
    in Tokyo's heights), self-calibration lands on the same offset; matching logs which it used; and the fixes
    with the automatic offset are within 0.25 m of horizontal RMS of those with the truth's offset (the truth's
    ellipsoidal heights less the model's ground and the antenna: +5.0 m)."""
    eps = drive["epochs"]
    a = calibrate(eps, tst_archive, MatchConfig(height_offset_m=-2.1), estimate_height=True).height_offset_m
    b = calibrate(eps, tst_archive, MatchConfig(height_offset_m=37.0), estimate_height=True).height_offset_m
    assert a is not None and b is not None and abs(a - b) < 0.5, (a, b)
    with caplog.at_level(logging.INFO, logger="shadowmatch.core.match.matching"):
        right = match_epochs(eps, tst_archive, MatchConfig(height_offset_m=5.0))
    assert any("height offset" in r.message and "given" in r.message for r in caplog.records)
    gt, idx = drive["gt"], drive["idx"]

    def h_rms(fixes: list[Fix]) -> float:
        d = [math.hypot(*geodetic_to_enu(fixes[j].lat_deg, fixes[j].lon_deg, 0.0, gt[k, 2], gt[k, 3], 0.0)[:2])
             for k, j in enumerate(idx)]
        return float(np.sqrt(np.mean(np.square(d))))

    assert abs(h_rms(default_fixes) - h_rms(right)) <= 0.25, (h_rms(default_fixes), h_rms(right))
