"""Candidates across tiles, estimators (ties), uncertainty, street axes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.candidates import CandidateSet, SearchArea, gather_candidates
from shadowmatch.core.match.estimates import estimate_position
from shadowmatch.core.match.street import street_axis_from_cov, street_axis_from_skymask
from shadowmatch.core.match.uncertainty import ellipse_from_cov, radius95_m
from tests.support.canyon import LAT0, LON0


def _grid_cands(n: int = 11, spacing: float = 1.0) -> CandidateSet:
    g = (np.arange(n) - n // 2) * spacing
    e, nn = np.meshgrid(g, g)
    e, nn = e.ravel(), nn.ravel()
    z = np.zeros(len(e), dtype=np.int64)
    return CandidateSet(0.0, 0.0, e, nn, np.zeros(len(e)), z, z, z, z, [], [], spacing)


def test_top_mean_averages_all_tied_candidates() -> None:
    c = _grid_cands()
    score = np.zeros(len(c))
    tied = np.flatnonzero((c.east_m == 3) & (np.abs(c.north_m) <= 2))  # 5 candidates at e=3, n=-2..2
    score[tied] = 5.0
    score[np.flatnonzero((c.east_m == -4) & (c.north_m == 0))] = 4.999  # within tolerance? no (tol 1e-6)
    est = estimate_position(c, score, score, "top_mean")
    assert est.n_top == 5 and est.east_m == pytest.approx(3.0) and est.north_m == pytest.approx(0.0)
    assert est.score == 5.0
    est2 = estimate_position(c, score, score, "top_mean", top_tolerance=0.01)
    assert est2.n_top == 6 and est2.east_m == pytest.approx((5 * 3 - 4) / 6)
    m = estimate_position(c, score, score, "max")
    assert (m.east_m, m.north_m) == (3.0, 0.0)
    with pytest.raises(InputError):
        estimate_position(c, score, score, "median")  # type: ignore[arg-type]


def test_weighted_estimate_and_covariance() -> None:
    c = _grid_cands(41, 0.5)
    sig_e, sig_n = 2.0, 0.8
    ll = -0.5 * ((c.east_m - 1.0) ** 2 / sig_e**2 + (c.north_m + 0.5) ** 2 / sig_n**2)
    est = estimate_position(c, ll, ll, "weighted")
    assert est.east_m == pytest.approx(1.0, abs=0.01) and est.north_m == pytest.approx(-0.5, abs=0.01)
    q = 0.25 / 12
    assert est.cov_en_m2[0, 0] == pytest.approx(sig_e**2 + q, rel=0.02)
    assert est.cov_en_m2[1, 1] == pytest.approx(sig_n**2 + q, rel=0.02)
    assert abs(est.cov_en_m2[0, 1]) < 1e-6


def test_ellipse_and_radius95() -> None:
    a, b, az = ellipse_from_cov(np.diag([4.0, 1.0]))
    assert (a, b, az) == (pytest.approx(2.0), pytest.approx(1.0), pytest.approx(90.0))
    th = math.radians(30.0)
    u = np.array([math.sin(th), math.cos(th)])
    v = np.array([u[1], -u[0]])
    cov = 9.0 * np.outer(u, u) + 1.0 * np.outer(v, v)
    a, b, az = ellipse_from_cov(cov)
    assert a == pytest.approx(3.0) and b == pytest.approx(1.0) and az == pytest.approx(30.0)
    assert radius95_m(np.eye(2)) == pytest.approx(math.sqrt(-2 * math.log(0.05)), rel=1e-3)
    assert radius95_m(np.diag([100.0, 1e-8])) == pytest.approx(1.96 * 10.0, rel=2e-3)  # 1-D limit
    r = radius95_m(cov)
    rng = np.random.default_rng(0)
    x = rng.multivariate_normal([0, 0], cov, 200000)
    assert np.mean(np.hypot(x[:, 0], x[:, 1]) <= r) == pytest.approx(0.95, abs=0.003)
    assert radius95_m(np.zeros((2, 2))) == 0.0


def test_street_axes() -> None:
    b = np.full(360, 60.0)
    b[[*range(0, 15), *range(345, 360), *range(165, 195)]] = 5.0  # open to the north and south
    assert street_axis_from_skymask(b) == pytest.approx(0.5, abs=1.0) or street_axis_from_skymask(b) > 179.0
    b2 = np.roll(b, 60)  # open towards 60 / 240 deg
    assert street_axis_from_skymask(np.stack([b2, b2])) == pytest.approx(60.5, abs=1.0)
    th = math.radians(60.0 + 90.0)  # error largest across a street at azimuth 60
    u = np.array([math.sin(th), math.cos(th)])
    v = np.array([u[1], -u[0]])
    assert street_axis_from_cov(64.0 * np.outer(u, u) + 4.0 * np.outer(v, v)) == pytest.approx(60.0)
    with pytest.raises(InputError):
        street_axis_from_skymask(np.zeros(7))


def test_search_area_ellipse() -> None:
    area = SearchArea(across_m=10.0, along_m=3.0, street_azimuth_deg=0.0)  # street runs north
    e = np.array([9.9, 0.0, 0.0, 5.0])
    n = np.array([0.0, 2.9, 3.1, 2.9])
    assert area.contains(e, n).tolist() == [True, True, False, False]


def test_gather_candidates_across_tile_borders(canyon) -> None:
    area = SearchArea.circle(25.0)
    c = gather_candidates(canyon, LAT0, LON0, area)
    assert len(c.skies) >= 2  # the circle spans several tiles
    assert np.all(np.diff(c.tile_of) >= 0)
    # every outdoor point of every tile within 25 m, and nothing else
    count = 0
    for tid in canyon.tile_ids():
        t = canyon.get_decoded(tid)
        e, n, _ = geodetic_to_enu(t.lat_deg, t.lon_deg, 0.0, LAT0, LON0, 0.0)
        count += int(np.sum(np.hypot(e, n) <= 25.0 - 1e-3))
    assert abs(len(c) - count) <= 2  # points exactly on the circle may go either way
    assert np.all(np.hypot(c.east_m, c.north_m) <= 25.0 + 1e-6)
    # positions agree with the decoder's lon/lat to the millimetre
    for k, t in enumerate(c.tiles):
        sel = c.tile_of == k
        e, n, _ = geodetic_to_enu(t.lat_deg[c.rows[sel]], t.lon_deg[c.rows[sel]], 0.0, LAT0, LON0, 0.0)
        assert np.max(np.abs(e - c.east_m[sel])) < 2e-3 and np.max(np.abs(n - c.north_m[sel])) < 2e-3
    # the boundary gathered per candidate equals the tile's own array
    az = np.array([10.5, 95.5, 270.5])
    b = c.boundary_at(az)
    j = len(c) // 2
    t = c.tiles[c.tile_of[j]]
    assert np.allclose(b[j], t.el_deg[c.rows[j], [10, 95, 270]])
    # indoor points (inside the blocks, |east| > 10 m) are never candidates
    assert np.all(np.abs(c.east_m[np.abs(c.north_m) < 10]) < 10.6)


def test_gather_outside_archive_is_empty(canyon) -> None:
    c = gather_candidates(canyon, LAT0 + 0.01, LON0, SearchArea.circle(30.0))
    assert len(c) == 0
    with pytest.raises(InputError):
        gather_candidates(canyon, LAT0, LON0, SearchArea(0.0, 1.0))
