"""Filters and the smoother: bounded state, motion from measured velocity, recovery from a wrong mode,
antenna height."""

from __future__ import annotations

import itertools
import math
import time
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.candidates import SearchArea, gather_candidates
from shadowmatch.core.match.filters import GridFilter
from shadowmatch.core.match.griddensity import MAX_CELLS, GridDensity
from shadowmatch.core.match.matching import MatchConfig, match_epochs
from shadowmatch.core.match.motion import step_between
from shadowmatch.core.match.visibility import raised_boundary
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from shadowmatch.core.tiles.edges import brute_force_bin_edges
from tests.support.canyon import LAT0, LON0

T0 = datetime(2024, 5, 1, 3, 0, tzinfo=UTC)


def _ep(k: int, lat: float, lon: float, *, sats: bool = True, vel: tuple[float, float] | None = None) -> Epoch:
    s = [SatelliteObs(constellation=Constellation.GPS, prn=i + 1, az_deg=float(a), el_deg=40.0, cn0_dbhz=40.0,
                      tracked=True) for i, a in enumerate(range(5, 360, 30))] if sats else []
    return Epoch(utc=T0 + timedelta(seconds=k), satellites=s, fix=InitialFix(lat_deg=lat, lon_deg=lon, accuracy_m=8.0),
                 velocity_enu_mps=None if vel is None else (vel[0], vel[1], 0.0), velocity_sigma_mps=0.3 if vel else None)


def test_density_moves_by_the_step_and_keeps_its_mass() -> None:
    d = GridDensity(np.array([[0.0]]), 100, 200)
    m = d.moved((3.0, -2.0), 1.0, ((0.0, 0.0), 6.0, 0.1))
    p = np.exp(m.lp)
    p /= p.sum()
    ys, xs = np.mgrid[: p.shape[0], : p.shape[1]]
    mx, my = float((p * (xs + m.gx0)).sum()), float((p * (ys + m.gy0)).sum())
    assert mx == pytest.approx(100 + 0.9 * 3.0, abs=0.05) and my == pytest.approx(200 - 0.9 * 2.0, abs=0.05)


def test_state_stays_bounded_without_candidates(canyon) -> None:
    """1,000 epochs without candidates (no satellites) after one good one: each is the conventional fix,
    flagged so; the window never exceeds MAX_CELLS and the run takes well under a second."""
    cfg = MatchConfig(filter="grid", motion="drive", calibrate="off")
    f = GridFilter(canyon, cfg)
    fix = f.step(_ep(0, LAT0, LON0))
    assert fix.ok
    t = time.process_time()  # CPU time: the machines running the tests are shared
    for k in range(1, 1001):
        out = f.step(_ep(k, LAT0, LON0, sats=False))
        assert out.ok and out.quality == "conventional" and (out.lat_deg, out.lon_deg) == (LAT0, LON0)
        assert out.reason is not None and "usable satellites" in out.reason
        assert f.density is None or max(f.density.shape) <= MAX_CELLS
    assert time.process_time() - t < 1.0
    assert f.density is None  # spread out and dropped: the next good epoch starts afresh
    assert f.step(_ep(1001, LAT0, LON0)).ok


def test_motion_step_uses_the_measured_velocity() -> None:
    cfg = MatchConfig(motion="drive")
    a = _ep(0, LAT0, LON0, vel=(3.0, 4.0))
    b = _ep(2, LAT0, LON0, vel=(5.0, 4.0))
    st = step_between(a, b, cfg.filter)
    assert (st.east_m, st.north_m) == pytest.approx((8.0, 8.0))
    assert st.sigma_m == pytest.approx(math.hypot(0.6, 0.3))
    assert st.alt is not None and st.alt[3] == pytest.approx(0.1)
    assert step_between(a, b, MatchConfig(motion="static").filter).east_m == 0.0
    none = step_between(_ep(0, LAT0, LON0), _ep(2, LAT0, LON0), cfg.filter)
    assert none.east_m == 0.0 and none.sigma_m == pytest.approx(16.0)  # random walk at 8 m/s


def test_filter_recovers_from_a_wrong_mode(canyon) -> None:
    """A filter that converged on the wrong footpath follows the evidence to the right one: it detects the
    conflict (n_recoveries) and its error falls epoch by epoch to the single-epoch level."""
    from tests.core.test_ranging import _ranging_epoch

    rng = np.random.default_rng(3)
    cfg = MatchConfig(filter="grid", motion="static", elevation_mask_deg=5.0, calibrate="off")
    f = GridFilter(canyon, cfg)
    wrong = [_ranging_epoch(canyon, 8.5, rng) for _ in range(5)]
    right = [_ranging_epoch(canyon, -8.5, rng) for _ in range(8)]
    for k, e in enumerate(wrong + right):
        e.utc = T0 + timedelta(seconds=k)
        e.gps_millis = None
        e.gps_millis = Epoch(utc=e.utc).gps_millis
    fixes = [f.step(e) for e in wrong + right]
    lat, lon, _ = enu_to_geodetic(-8.5, 0.0, 0.0, LAT0, LON0, 0.0)
    err = [math.hypot(*geodetic_to_enu(x.lat_deg, x.lon_deg, 0.0, float(lat), float(lon), 0.0)[:2]) for x in fixes[5:]]
    assert f.n_recoveries >= 1
    assert err[-1] < 2.5 and all(b <= a + 0.3 for a, b in itertools.pairwise(err)), err


def test_smoother_and_filters_run_on_tracks_and_restart_after_gaps(canyon) -> None:
    eps = [_ep(k, LAT0, LON0) for k in range(5)] + [_ep(k + 100, LAT0, LON0) for k in range(5)]
    for filt in ("grid", "particle", "smoother"):
        fixes = match_epochs(eps, canyon, MatchConfig(filter=filt, calibrate="off"))
        assert len(fixes) == 10 and all(x.ok for x in fixes) and {x.filter for x in fixes} == {filt}


def test_raised_boundary_is_exact_for_the_stored_edges(canyon) -> None:
    c = gather_candidates(canyon, LAT0, LON0, SearchArea.circle(12.0))
    t = c.tiles[0]
    rows = c.rows[c.tile_of == 0][:40]
    raised = raised_boundary(t.el_deg[rows], t.dist_m[rows], 2.0)
    assert np.allclose(t.el_deg_raised(2.0)[rows], raised, atol=1e-4)
    pz = t.ground_h_m[rows] + t.boundaries.height_above_ground_m + 2.0
    _, el, _ = brute_force_bin_edges(t.east_m[rows], t.north_m[rows], pz, t.boundaries.edges_m, t.n_az)
    # where the same edge still wins (the common case in a canyon), the raised boundary is exact
    close = np.abs(el - raised) < 0.05
    assert close.mean() > 0.97
    assert np.all(raised <= t.el_deg[rows] + 1e-4)  # raising the antenna only lowers the boundary
    hi = gather_candidates(canyon, LAT0, LON0, SearchArea.circle(12.0), antenna_height_m=3.5)
    assert np.allclose(hi.h_m, c.h_m + 2.0)
