"""3D-mapping-aided ranging: the densities, the clock, the residuals, and the ranging term in matching."""

from __future__ import annotations

import math
from datetime import UTC, datetime

import numpy as np
import pytest

from shadowmatch.core.geodesy import enu_rotation, enu_to_geodetic, geodetic_to_ecef, geodetic_to_enu
from shadowmatch.core.match.candidates import SearchArea, gather_candidates
from shadowmatch.core.match.matching import MatchConfig, match_epoch
from shadowmatch.core.match.ranging import (
    RangingData,
    clock_offsets,
    log_emg,
    log_gauss,
    log_ndtr,
    pr_sigma_m,
    ranging_residuals,
)
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from tests.support.canyon import LAT0, LON0

T0 = datetime(2024, 5, 1, 3, 0, tzinfo=UTC)

# log Φ at a few points (high-precision values)
NDTR = {-40.0: -804.6084420137538, -10.0: -53.23128515051247, -3.0: -6.6077262215103475, -1.0: -1.8410216450092636,
        0.0: -0.6931471805599453, 1.0: -0.17275377902344988, 3.0: -0.0013508099647481938}


def test_log_ndtr_matches_reference_values() -> None:
    x = np.array(list(NDTR))
    assert np.allclose(log_ndtr(x), list(NDTR.values()), rtol=1e-6, atol=1e-7)
    assert np.all(np.isfinite(log_ndtr(np.array([-1e3, 1e3]))))


@pytest.mark.parametrize(("sigma", "scale"), [(0.5, 40.0), (3.0, 20.0), (10.0, 5.0)])
def test_emg_is_a_density_with_the_right_mean(sigma: float, scale: float) -> None:
    d = np.linspace(-20 * sigma - 10, 20 * scale + 20 * sigma, 400_001)
    p = np.exp(log_emg(d, np.full_like(d, sigma), scale))
    step = d[1] - d[0]
    assert np.sum(p) * step == pytest.approx(1.0, abs=2e-4)
    assert np.sum(p * d) * step == pytest.approx(scale, rel=2e-3)  # mean of the delay; the noise has mean 0
    g = np.exp(log_gauss(d, np.full_like(d, sigma)))
    assert np.sum(g) * step == pytest.approx(1.0, abs=1e-4)


def test_sigma_grows_at_low_elevation_and_low_cn0() -> None:
    s = pr_sigma_m(np.array([90.0, 15.0, 90.0, 90.0]), np.array([45.0, 45.0, 25.0, np.nan]), 0.5, 45.0)
    assert s[0] == pytest.approx(0.5 * math.sqrt(2.0))
    assert s[1] > 2 * s[0] and s[2] == pytest.approx(10 * s[0]) and s[0] < s[3] < s[2]


def test_clock_is_the_median_of_predicted_los_residuals_per_group() -> None:
    v = np.array([[10.0, 12.0, 11.0, 100.0, 3.0, 5.0], [10.0, 12.0, 11.0, 100.0, 3.0, 5.0]])
    group = np.array([0, 0, 0, 0, 3, 3])
    los = np.array([[True, True, True, False, True, True], [False, False, False, False, False, False]])
    b, fac = clock_offsets(v, los, group, np.ones(6))
    assert np.allclose(b[0], [11, 11, 11, 11, 4, 4])
    assert np.allclose(b[1], [10, 10, 10, 10, 3, 3])  # no predicted LOS: the smallest residual
    assert fac[0] == pytest.approx(2 * 0.5 * math.log(2 * math.pi) - 0.5 * math.log(3) - 0.5 * math.log(2))
    assert fac[1] == 0.0


def test_residuals_are_exact_within_a_search_area() -> None:
    lat0, lon0, h0 = 22.3, 114.17, 5.0
    rng = np.random.default_rng(1)
    x0 = np.asarray(geodetic_to_ecef(lat0, lon0, h0)).reshape(3)
    dirs = rng.normal(size=(8, 3))
    dirs[:, 2] = np.abs(dirs[:, 2]) + 0.3
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    sat = x0 + (dirs @ enu_rotation(lat0, lon0)) * 2.2e7
    clock = 1234.5
    cand_enu = rng.uniform(-60, 60, (50, 3))
    cand_enu[:, 2] = rng.uniform(-3, 3, 50)
    pr = np.linalg.norm(sat - x0, axis=1) + clock
    data = RangingData(np.arange(8), sat, pr, np.zeros(8, dtype=np.int64), np.ones(8))
    v = ranging_residuals(data, lat0, lon0, h0, cand_enu[:, 0], cand_enu[:, 1], cand_enu[:, 2])
    for k in range(50):
        lat, lon, h = enu_to_geodetic(*cand_enu[k], lat0, lon0, h0)
        x = np.asarray(geodetic_to_ecef(float(lat), float(lon), float(h))).reshape(3)
        exact = pr - np.linalg.norm(sat - x, axis=1)
        assert np.max(np.abs(v[k] - exact)) < 1e-3


def _ranging_epoch(canyon, east_m: float, rng: np.random.Generator) -> Epoch:
    """Satellites all around at 25–70°, tracked when the truth (east_m, 0) sees them; corrected
    pseudoranges with 0.5 m noise and 40 m delays for the blocked ones; an initial fix 12 m across."""
    lat, lon, _ = enu_to_geodetic(east_m, 0.0, 0.0, LAT0, LON0, 0.0)
    c = gather_candidates(canyon, float(lat), float(lon), SearchArea.circle(2.0))
    j = c.nearest(0.0, 0.0)
    az = np.arange(7.0, 360.0, 24.0)
    el = 25.0 + 45.0 * (np.arange(len(az)) % 4) / 3.0
    b = c.boundary_at(az)[j]
    h = float(c.h_m[j])
    x = np.asarray(geodetic_to_ecef(float(lat), float(lon), h)).reshape(3)
    rot = enu_rotation(float(lat), float(lon))
    sats = []
    for k, (a, e, bb) in enumerate(zip(az, el, b, strict=True)):
        u = np.array([math.cos(math.radians(e)) * math.sin(math.radians(a)),
                      math.cos(math.radians(e)) * math.cos(math.radians(a)), math.sin(math.radians(e))])
        s = x + (u @ rot) * 2.2e7
        vis = e > bb + 1.0
        pr = 2.2e7 + 500.0 + rng.normal(0, 0.5) + (0.0 if vis else 40.0 + rng.exponential(20.0))
        sats.append(SatelliteObs(constellation=Constellation.GPS, prn=k + 1, az_deg=float(a), el_deg=float(e),
                                 cn0_dbhz=42.0, tracked=True, pr_corrected_m=float(pr),
                                 sat_ecef_m=(float(s[0]), float(s[1]), float(s[2]))))
    init = enu_to_geodetic(east_m + 12.0 * (-1 if east_m > 0 else 1), 3.0, 0.0, LAT0, LON0, 0.0)
    return Epoch(utc=T0, satellites=sats, fix=InitialFix(lat_deg=float(init[0]), lon_deg=float(init[1]), accuracy_m=10.0))


def test_ranging_places_the_receiver_on_the_right_footpath(canyon) -> None:
    rng = np.random.default_rng(7)
    for east in (-8.5, 8.5):
        ep = _ranging_epoch(canyon, east, rng)
        lat, lon, _ = enu_to_geodetic(east, 0.0, 0.0, LAT0, LON0, 0.0)
        on = match_epoch(ep, canyon, MatchConfig(elevation_mask_deg=5.0))
        off = match_epoch(ep, canyon, MatchConfig(elevation_mask_deg=5.0, ranging="off"))
        err_on = math.hypot(*geodetic_to_enu(on.lat_deg, on.lon_deg, 0.0, float(lat), float(lon), 0.0)[:2])
        err_off = math.hypot(*geodetic_to_enu(off.lat_deg, off.lon_deg, 0.0, float(lat), float(lon), 0.0)[:2])
        assert err_on < 2.0, (east, err_on)
        assert err_on < err_off
        assert on.search_radius_m is not None and on.search_radius_m >= 30.0


def test_search_radius_follows_the_fix_covariance() -> None:
    cfg = MatchConfig()
    assert cfg.search.radius_for(None) == cfg.search.radius_m
    assert cfg.search.radius_for([[25.0, 0.0], [0.0, 4.0]]) == cfg.search.radius_m  # 3·5 m < 30 m
    assert cfg.search.radius_for([[400.0, 0.0], [0.0, 100.0]]) == pytest.approx(60.0)
    assert cfg.search.radius_for([[16.0**2, 0.0], [0.0, 1.0]]) == pytest.approx(48.0)
    assert MatchConfig(search_sigma_k=None).search.radius_for([[1e4, 0.0], [0.0, 1e4]]) == cfg.search.radius_m
