"""Honest SPP uncertainty on real recordings: the 95 % radius of each fix holds the truth in 90–97 % of
the epochs (the formal covariance held it in 55 % on the TST drive and in 100 % of the static epochs).
The calibration was fitted on the TST static and Tokyo recordings; the TST drive is held out."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.gnss.spp import SppOptions
from shadowmatch.core.match.uncertainty import radius95_m
from shadowmatch.core.obs.readers.rinex import rinex_epochs
from tests.conftest import shared_data_dir

DATA = shared_data_dir()
STATIC = DATA / "hk_tst" / "static_2020"
DRIVE = DATA / "hk_tst" / "drive_2019"


def _truth_by_tow(path) -> dict[int, tuple[float, float]]:
    out = {}
    for line in path.read_text().splitlines():
        f = line.split(",")
        try:
            out[round(float(f[1]))] = (float(f[2]), float(f[3]))
        except (ValueError, IndexError):
            continue
    return out


def _coverage(epochs, truth) -> tuple[int, float]:
    inside = []
    for e in epochs:
        t = truth(e)
        if e.fix is None or t is None:
            continue
        de, dn, _ = geodetic_to_enu(e.fix.lat_deg, e.fix.lon_deg, 0.0, t[0], t[1], 0.0)
        inside.append(math.hypot(float(de), float(dn)) <= radius95_m(np.asarray(e.fix.cov_matrix_m2())[:2, :2]))
    return len(inside), 100.0 * float(np.mean(inside))


def _tow(e) -> int:
    return round((e.gps_millis / 1000.0) % 604800.0)


@pytest.mark.slow
def test_drive_95_percent_radius_holds_the_truth_90_to_97_percent() -> None:
    obs = DRIVE / "COM3_190428_124409.obs"
    if not obs.exists():
        pytest.skip(f"{obs} absent")
    truth = _truth_by_tow(DRIVE / "groundTruth_TST_part1.csv")
    eps = rinex_epochs(obs, [DRIVE / "hksc1180.19n", DRIVE / "hksc1180.19b"])
    n, pct = _coverage(eps, lambda e: truth.get(_tow(e)))
    assert n >= 100
    assert 90.0 <= pct <= 97.0, pct
    formal = rinex_epochs(obs, [DRIVE / "hksc1180.19n", DRIVE / "hksc1180.19b"], opts=SppOptions(calibrate_cov=False))
    assert _coverage(formal, lambda e: truth.get(_tow(e)))[1] < 70.0  # what the regression was


@pytest.mark.slow
def test_static_95_percent_radius_holds_the_truth_90_to_97_percent() -> None:
    obs = STATIC / "2020_06_03_TST_03.obs"
    if not obs.exists():
        pytest.skip(f"{obs} absent")
    navs = sorted(p for p in STATIC.glob("hksc155*.20?") if p.suffix[-1] in "nglb")
    a = np.loadtxt(STATIC / "groundTruth_TST.csv", delimiter=",", ndmin=2)
    point = (float(a[0, 2]), float(a[0, 3]))
    n, pct = _coverage(rinex_epochs(obs, navs), lambda e: point)
    assert n >= 900
    assert 90.0 <= pct <= 97.0, pct
