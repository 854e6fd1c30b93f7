"""match_epoch / match_epochs on a generated canyon with simulated observations (the tools' simulator)."""

from __future__ import annotations

from collections import defaultdict
from datetime import UTC, datetime

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import MatchConfig, match_epoch, match_epochs
from shadowmatch.core.obs.observations import Epoch, InitialFix
from shadowmatch.evaluation.simulation import SimParams, simulate
from tests.support.canyon import LAT0, LON0, canyon_cross_m, canyon_latlon

T0 = datetime(2024, 5, 1, 3, 0, tzinfo=UTC)


_ll = canyon_latlon
_cross = canyon_cross_m


@pytest.fixture(scope="module")
def sites_sim(canyon):
    """Paired static sites on both footpaths (east ±8.5 m), 8 epochs each, 30 s apart."""
    sites = [_ll(side * 8.5, n) for n in (-15.0, -5.0, 5.0, 15.0) for side in (-1, 1)]
    return simulate(canyon, [[s] * 8 for s in sites], T0, 30.0, seed=3)


def test_fix_fields_are_filled(canyon, sites_sim) -> None:
    ep = sites_sim.epochs[0]
    fix = match_epoch(ep, canyon)
    assert fix.ok and fix.reason is None
    for name in ("lat_deg", "lon_deg", "h_m", "cov_en_m2", "sigma_east_m", "sigma_north_m", "ellipse_semi_major_m",
                 "ellipse_semi_minor_m", "ellipse_azimuth_deg", "radius95_m", "score", "street_azimuth_deg"):
        assert getattr(fix, name) is not None, name
    assert fix.n_candidates > 500 and 1 <= fix.n_top <= fix.n_candidates and fix.n_satellites >= 4
    assert fix.quality in ("good", "fair", "poor")
    assert fix.ellipse_semi_major_m >= fix.ellipse_semi_minor_m > 0
    assert fix.radius95_m >= fix.ellipse_semi_major_m
    assert (fix.init_lat_deg, fix.init_lon_deg) == (ep.fix.lat_deg, ep.fix.lon_deg)
    assert fix.scheme == "prob" and fix.filter == "none"
    assert fix.street_azimuth_deg == pytest.approx(0.0, abs=4.0) or fix.street_azimuth_deg > 176.0


def test_bad_luck_gives_reasons_not_exceptions(canyon, sites_sim) -> None:
    ep = sites_sim.epochs[0]
    no_fix = ep.model_copy(update={"fix": None})
    f = match_epoch(no_fix, canyon)
    assert not f.ok and "initial fix" in f.reason and f.lat_deg is None
    few = ep.model_copy(update={"satellites": ep.satellites[:2]})
    f = match_epoch(few, canyon)  # no shadow-matching evidence: the conventional fix, flagged, with the reason
    assert f.ok and f.quality == "conventional" and "usable satellites" in f.reason
    assert (f.lat_deg, f.lon_deg) == (few.fix.lat_deg, few.fix.lon_deg)
    far = ep.model_copy(update={"fix": InitialFix(lat_deg=LAT0 + 0.02, lon_deg=LON0)})
    f = match_epoch(far, canyon)
    assert f.ok and f.quality == "conventional" and "coverage" in f.reason
    masked = match_epoch(ep, canyon, MatchConfig(elevation_mask_deg=60.0, min_satellites=30))
    assert masked.quality == "conventional" and "usable satellites" in masked.reason
    with pytest.raises(InputError):
        match_epoch("not an epoch", canyon)  # type: ignore[arg-type]


def _cross_errors(fixes: list[Fix], truth) -> np.ndarray:
    return np.array([abs(_cross(f, t.lat_deg, t.lon_deg)) if f.ok else np.nan for f, t in zip(fixes, truth, strict=True)])


@pytest.mark.parametrize("scheme", ["ss32", "ss33", "prob"])
def test_simulated_sites_mostly_on_the_correct_side(canyon, sites_sim, scheme: str) -> None:
    fixes = [match_epoch(e, canyon, MatchConfig(scheme=scheme)) for e in sites_sim.epochs]
    err = _cross_errors(fixes, sites_sim.truth)
    init = np.array([abs(_cross_init(e, t)) for e, t in zip(sites_sim.epochs, sites_sim.truth, strict=True)])
    assert np.all(np.isfinite(err))
    assert np.mean(err <= 5.0) >= 0.7, scheme
    assert np.sqrt(np.mean(err**2)) < np.sqrt(np.mean(init**2)), scheme  # better than the conventional fix


def _cross_init(ep: Epoch, t) -> float:
    de, _, _ = geodetic_to_enu(ep.fix.lat_deg, ep.fix.lon_deg, 0.0, t.lat_deg, t.lon_deg, 0.0)
    return float(de)


def test_gauss_newton_variant_runs(canyon, sites_sim) -> None:
    fixes = [match_epoch(e, canyon, MatchConfig(scheme="gn")) for e in sites_sim.epochs[::4]]
    assert all(f.ok and f.scheme == "gn" for f in fixes)
    err = _cross_errors(fixes, sites_sim.truth[::4])
    assert np.all(np.isfinite(err)) and np.all(err < 30.0)
    fixes2 = [match_epoch(e, canyon, MatchConfig(scheme="gn", gn_start="candidate")) for e in sites_sim.epochs[::4]]
    assert all(f.ok for f in fixes2)


def test_street_search_and_prior(canyon, sites_sim) -> None:
    ep = sites_sim.epochs[5]
    f_circle = match_epoch(ep, canyon)
    f_street = match_epoch(ep, canyon, MatchConfig(search="street", radius_m=30.0, along_radius_m=8.0))
    assert f_street.ok and f_street.n_candidates < f_circle.n_candidates
    f_prior = match_epoch(ep, canyon, MatchConfig(scheme="prob", prior="initial"))
    assert f_prior.ok


@pytest.mark.parametrize("filt", ["grid", "particle"])
def test_filter_beats_single_epoch_static(canyon, filt: str) -> None:
    """A static receiver on each footpath for 20 epochs: the filter's cross-street error is lower."""
    sites = [_ll(side * 8.5, n) for n in (-10.0, 10.0) for side in (-1, 1)]
    sim = simulate(canyon, [[s] * 20 for s in sites], T0, 5.0, seed=11)
    cfg = MatchConfig(scheme="prob", p_untracked=0.1)
    single = _cross_errors([match_epoch(e, canyon, cfg) for e in sim.epochs], sim.truth)
    fcfg = cfg.updated(filter=filt, motion="static")
    filtered = _cross_errors(match_epochs(sim.epochs, canyon, fcfg), sim.truth)
    by_site: dict[int, list[int]] = defaultdict(list)
    for i, t in enumerate(sim.truth):
        by_site[t.site].append(i)
    assert len(by_site) == 4
    rms_s, rms_f = np.sqrt(np.nanmean(single**2)), np.sqrt(np.nanmean(filtered**2))
    assert rms_f < rms_s, (rms_f, rms_s)


@pytest.mark.parametrize("filt", ["grid", "particle"])
def test_filter_beats_single_epoch_moving(canyon, filt: str) -> None:
    """A walk north along the west footpath and back south along the east one, 1.4 m/s."""
    from shadowmatch.evaluation.simulation import walk_path

    tracks, heads = [], []
    for side, (n0, n1) in ((-1, (-25.0, 25.0)), (1, (25.0, -25.0))):
        pos, _ = walk_path([_ll(side * 8.5, n0), _ll(side * 8.5, n1)], 1.4, 1.0)
        tracks.append(pos)
        heads.append([0.0] * len(pos))
    sim = simulate(canyon, tracks, T0, 1.0, seed=5, headings_deg=heads, params=SimParams(init_corr_time_s=10.0))
    cfg = MatchConfig(scheme="ss32")
    single = _cross_errors([match_epoch(e, canyon, cfg) for e in sim.epochs], sim.truth)
    filtered = _cross_errors(match_epochs(sim.epochs, canyon, cfg.updated(filter=filt)), sim.truth)
    assert np.sqrt(np.nanmean(filtered**2)) < np.sqrt(np.nanmean(single**2))
    assert np.mean(filtered <= 5.0) >= np.mean(single <= 5.0)
