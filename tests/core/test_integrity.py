"""Never confidently wrong: evidence bounds the state, the archive's coverage, consistency checks, the height
datum. Synthetic canyon archive (no shared data needed); the real drive is in tests/tools/test_coverage_gaps.py."""

from __future__ import annotations

import math
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from shadowmatch.core.geodesy import enu_rotation, enu_to_geodetic, geodetic_to_ecef, geodetic_to_enu
from shadowmatch.core.geoid import geoid_undulation_m
from shadowmatch.core.match.candidates import Region, SearchArea, gather_regions
from shadowmatch.core.match.datum import height_offset_prior, with_height_offset
from shadowmatch.core.match.filters import GridFilter, ParticleFilter, evidence_prior
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.griddensity import GridDensity
from shadowmatch.core.match.integrity import CONSISTENCY_D2, consistency, widened
from shadowmatch.core.match.likelihood import score_epoch
from shadowmatch.core.match.matching import MatchConfig, match_epoch, match_epochs
from shadowmatch.core.match.motion import VELOCITY_BIAS_SIGMA_MPS
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
from tests.support.canyon import LAT0, LON0

T0 = datetime(2024, 5, 1, 3, 0, tzinfo=UTC)
STREET_EAST_M = -5.0  # the track runs north along the canyon's street, 5 m west of its centre line


def _sky(canyon, east_m: float, north_m: float) -> tuple[float, np.ndarray | None]:
    """The ground height and boundary at the nearest grid point (None outside the archive: open sky)."""
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, LAT0, LON0, 0.0)
    c = gather_regions(canyon, float(lat), float(lon), [Region(float(lat), float(lon), SearchArea.circle(1.5))])
    if len(c) == 0:
        return 1.5, None
    j = c.nearest(0.0, 0.0)
    return float(c.h_m[j]), c.boundary_at(AZ)[j]


AZ = np.arange(7.0, 360.0, 24.0)
EL = 25.0 + 45.0 * (np.arange(len(AZ)) % 4) / 3.0


def _epoch(canyon, k: int, east_m: float, north_m: float, v_en: tuple[float, float], rng: np.random.Generator,
           spp_err_m: tuple[float, float] | None = None) -> Epoch:
    """An epoch at (east, north) [m] from the canyon's origin: satellites all around, tracked and line of sight
    where the truth sees them (open sky outside the archive), corrected pseudoranges (0.5 m noise, NLOS +40 m),
    a measured velocity, and a conventional fix with 6 m σ (its error ``spp_err_m``, else drawn)."""
    h, b = _sky(canyon, east_m, north_m)
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, LAT0, LON0, 0.0)
    x = np.asarray(geodetic_to_ecef(float(lat), float(lon), h)).reshape(3)
    rot = enu_rotation(float(lat), float(lon))
    sats = []
    for i, (a, e) in enumerate(zip(AZ, EL, strict=True)):
        u = np.array([math.cos(math.radians(e)) * math.sin(math.radians(a)),
                      math.cos(math.radians(e)) * math.cos(math.radians(a)), math.sin(math.radians(e))])
        s = x + (u @ rot) * 2.2e7
        vis = b is None or e > b[i] + 1.0
        pr = 2.2e7 + 500.0 + rng.normal(0, 0.5) + (0.0 if vis else 40.0 + rng.exponential(20.0))
        sats.append(SatelliteObs(constellation=Constellation.GPS, prn=i + 1, az_deg=float(a), el_deg=float(e),
                                 cn0_dbhz=45.0 if vis else 30.0, tracked=True, pr_corrected_m=float(pr),
                                 sat_ecef_m=(float(s[0]), float(s[1]), float(s[2]))))
    de, dn = spp_err_m if spp_err_m is not None else tuple(rng.normal(0.0, 6.0, 2))
    ilat, ilon, _ = enu_to_geodetic(east_m + de, north_m + dn, 0.0, LAT0, LON0, 0.0)
    return Epoch(utc=T0 + timedelta(seconds=k), satellites=sats,
                 fix=InitialFix(lat_deg=float(ilat), lon_deg=float(ilon), h_m=h, accuracy_m=6.0, source="spp"),
                 velocity_enu_mps=(v_en[0], v_en[1], 0.0), velocity_sigma_mps=0.3)


def _track(canyon, seed: int = 5) -> tuple[list[Epoch], list[tuple[float, float]]]:
    """North along the street inside the archive (12 s), out of it northwards to 200 m (30 s), back south
    (30 s), and along the street again (12 s), at 5 m/s."""
    rng = np.random.default_rng(seed)
    pts: list[tuple[float, float, tuple[float, float]]] = []
    y = -30.0
    for _ in range(12 + 34):
        pts.append((STREET_EAST_M, y, (0.0, 5.0)))
        y += 5.0
    for _ in range(34 + 12):
        pts.append((STREET_EAST_M, y, (0.0, -5.0)))
        y -= 5.0
    eps = [_epoch(canyon, k, e, n, v, rng) for k, (e, n, v) in enumerate(pts)]
    return eps, [(e, n) for e, n, _ in pts]


def _err_m(fix: Fix, east_m: float, north_m: float) -> float:
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, LAT0, LON0, 0.0)
    de, dn, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, 0.0, float(lat), float(lon), 0.0)
    return math.hypot(float(de), float(dn))


def _inside(canyon, east_m: float, north_m: float) -> bool:
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, LAT0, LON0, 0.0)
    tid, _ = canyon.scheme.nearest_point(float(lon), float(lat))
    return tid in canyon


def test_uncovered_cells_join_the_candidates_last_without_a_boundary(canyon) -> None:
    """At the archive's edge, a search gathers the covered outdoor cells and, after them, the cells of the
    tiles the archive does not hold: no boundary (NaN), no prediction, on every second cell."""
    lat, lon, _ = enu_to_geodetic(STREET_EAST_M, 60.0, 0.0, LAT0, LON0, 0.0)
    region = [Region(float(lat), float(lon), SearchArea.circle(40.0))]
    c = gather_regions(canyon, float(lat), float(lon), region, uncovered=True)
    nc = c.n_covered
    assert 0 < nc < len(c)
    assert not c.uncovered_mask[:nc].any() and c.uncovered_mask[nc:].all()
    assert np.all(c.rows[nc:] == -1) and np.all(np.isnan(c.h_m[nc:]))
    assert np.all(c.gx[nc:] % 2 == 0) and np.allclose(c.area_log[nc:], math.log(4.0))
    a_red, a_full = c.masks(AZ, EL)
    assert not a_full[:, nc:].any() and not a_red[:, nc:].any()
    assert np.isnan(c.boundary_at(AZ)[nc:]).all()
    only = gather_regions(canyon, float(lat), float(lon), region)
    assert len(only) == nc and np.array_equal(only.gx, c.gx[:nc])


def test_far_apart_regions_are_gathered_separately(canyon) -> None:
    """The conventional fix's region and a filter's prediction 400 m away are both searched, each whole,
    without gathering the tiles between them."""
    lat, lon, _ = enu_to_geodetic(STREET_EAST_M, 0.0, 0.0, LAT0, LON0, 0.0)
    flat, flon, _ = enu_to_geodetic(STREET_EAST_M, 400.0, 0.0, LAT0, LON0, 0.0)
    regions = [Region(float(lat), float(lon), SearchArea.circle(20.0)),
               Region(float(flat), float(flon), SearchArea.circle(20.0))]
    c = gather_regions(canyon, float(lat), float(lon), regions, uncovered=True, max_tiles=8)
    far = c.north_m > 300.0
    assert far.any() and c.uncovered_mask[far].all()  # the far region lies beyond the archive
    assert (~far & ~c.uncovered_mask).sum() > 500  # the near one is searched in full


def test_an_epoch_outside_the_coverage_gets_its_conventional_fix(canyon) -> None:
    rng = np.random.default_rng(1)
    out = _epoch(canyon, 0, STREET_EAST_M, 300.0, (0.0, 0.0), rng)
    fix = match_epoch(out, canyon)
    assert fix.ok and fix.quality == "conventional" and "coverage" in (fix.reason or "")
    assert (fix.lat_deg, fix.lon_deg) == (out.fix.lat_deg, out.fix.lon_deg)
    assert fix.radius95_m == pytest.approx(6.0 * math.sqrt(-2 * math.log(0.05)), rel=1e-3)
    inside = _epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng)
    fix = match_epoch(inside, canyon)
    assert fix.quality in ("good", "fair") and _err_m(fix, STREET_EAST_M, 0.0) < 3.0


@pytest.mark.parametrize("filt", ["smoother", "grid", "particle"])
def test_a_track_that_leaves_the_archive_is_never_held_at_its_edge(canyon, filt: str) -> None:
    """The track leaves the archive for a minute and comes back. Outside, every fix is the conventional one,
    flagged so; no fix is invented at the archive's edge; back inside, the fixes follow the receiver again
    within a few epochs. With ``uncovered_cells`` off (the behaviour before), the smoother holds fixes at the
    edge while the receiver is 100 m and more beyond it."""
    eps, truth = _track(canyon)
    fixes = match_epochs(eps, canyon, MatchConfig(filter=filt, motion="drive", calibrate="off"))
    assert len(fixes) == len(eps)
    back = None
    for k, (f, (e, n)) in enumerate(zip(fixes, truth, strict=True)):
        assert f.ok
        if n > 80.0:  # well beyond the archive: its conventional fix
            assert f.quality == "conventional", (k, n, f.quality, f.reason)
        if f.quality in ("good", "fair"):
            assert _err_m(f, e, n) <= f.radius95_m + 1.0, (k, n, _err_m(f, e, n), f.radius95_m)
        if k > 46 and n < 30.0 and back is None:
            back = k
    assert back is not None
    late = [_err_m(f, e, n) for f, (e, n) in zip(fixes[back + 4:], truth[back + 4:], strict=True)]
    assert max(late) < 3.0, late
    if filt == "smoother":
        old = match_epochs(eps, canyon, MatchConfig(filter=filt, motion="drive", calibrate="off",
                                                    uncovered_cells=False))
        held = [k for k, (f, (_, n)) in enumerate(zip(old, truth, strict=True))
                if n > 100.0 and f.quality in ("good", "fair", "poor")]
        assert held  # the mechanism this guards against: fixes at the edge, the receiver far beyond


def test_the_filter_leaves_a_wrong_mode_far_away_within_a_few_epochs(canyon) -> None:
    """A grid filter whose state sits 250 m from the receiver (a wrong lock after a gap) moves to the
    evidence at the first epochs: its prior always holds the conventional fix's region as a hypothesis."""
    rng = np.random.default_rng(2)
    f = GridFilter(canyon, MatchConfig(filter="grid", motion="drive", calibrate="off"))
    first = f.step(_epoch(canyon, 0, STREET_EAST_M, 250.0, (0.0, 0.0), rng))  # outside: conventional
    assert first.quality == "conventional"
    errs = [_err_m(f.step(_epoch(canyon, k, STREET_EAST_M, 0.0, (0.0, 0.0), rng)), STREET_EAST_M, 0.0)
            for k in range(1, 6)]
    assert errs[1] < 3.0 and max(errs[2:]) < 3.0, errs


def test_dead_reckoning_widens_with_the_time_since_the_last_update(canyon) -> None:
    """Without candidates the state is only predicted; a velocity bias makes its spread grow with the time since
    the last update: after 40 s, at least σ_b · 40 s, wider than the conventional fix's 6 m."""
    rng = np.random.default_rng(3)
    f = GridFilter(canyon, MatchConfig(filter="grid", motion="drive", calibrate="off"))
    f.step(_epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng))
    for k in range(1, 41):
        e = _epoch(canyon, k, STREET_EAST_M, 0.0, (0.0, 0.0), rng).model_copy(update={"satellites": []})
        assert f.step(e).quality == "conventional"
        assert f.density is None or max(f.density.shape) <= 400
    if f.density is not None:
        w = np.exp(f.density.lp - f.density.lp.max())
        w /= w.sum()
        ys = np.arange(f.density.shape[0])
        sd = math.sqrt(float(w.sum(axis=1) @ (ys - w.sum(axis=1) @ ys) ** 2)) * f.spacing_m
        assert sd >= 0.9 * VELOCITY_BIAS_SIGMA_MPS * 40.0 > 6.0
    assert f.since_update_s == pytest.approx(40.0)


def test_the_evidence_prior_is_the_conventional_fixs_gaussian(canyon) -> None:
    rng = np.random.default_rng(4)
    ep = _epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng, spp_err_m=(0.0, 0.0))
    es = score_epoch(ep, canyon, MatchConfig())
    lp = evidence_prior(es)
    j = int(np.argmax(lp))
    assert math.hypot(es.cands.east_m[j], es.cands.north_m[j]) < 1.5  # the peak at the conventional fix
    assert 0.5 < float(np.exp(lp).sum()) <= 1.0  # a probability mass over the cells (some lie indoors)


def test_consistency_checks_and_the_widened_covariance() -> None:
    ok = consistency("x", (1.0, 0.0), np.eye(2), (0.0, 0.0), np.eye(2))
    assert ok.passed and ok.d2 == pytest.approx(0.5)
    bad = consistency("the conventional fix", (30.0, 0.0), np.eye(2) * 4.0, (0.0, 0.0), np.eye(2) * 25.0)
    assert not bad.passed and bad.d2 == pytest.approx(900.0 / 29.0) and bad.d2 > CONSISTENCY_D2
    assert "30 m apart" in bad.describe()
    assert np.allclose(widened(np.eye(2), [ok, bad]), np.eye(2) + np.diag([900.0, 0.0]))


def test_a_fix_against_its_conventional_fix_is_poor_and_widened(canyon) -> None:
    """A conventional fix 40 m off with a 2 m σ that it does not deserve: the shadow-matching fix is right but
    cannot be both; it is poor, and its 95 % radius holds the conventional fix too."""
    rng = np.random.default_rng(6)
    ep = _epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng)
    lat, lon, _ = enu_to_geodetic(STREET_EAST_M + 25.0, 0.0, 0.0, LAT0, LON0, 0.0)
    far = ep.model_copy(update={"fix": InitialFix(lat_deg=float(lat), lon_deg=float(lon), accuracy_m=2.0)})
    fix = match_epoch(far, canyon, MatchConfig(radius_m=40.0))
    assert fix.quality == "poor" and "conventional fix" in (fix.reason or "")
    d = math.hypot(*geodetic_to_enu(fix.lat_deg, fix.lon_deg, 0.0, float(lat), float(lon), 0.0)[:2])
    assert fix.radius95_m >= d


def test_particles_also_move_to_the_evidence(canyon) -> None:
    rng = np.random.default_rng(8)
    pf = ParticleFilter(canyon, MatchConfig(filter="particle", motion="drive", calibrate="off", n_particles=500))
    pf.step(_epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng))
    assert pf.xy is not None
    pf.xy = pf.xy + np.array([0.0, 35.0])  # every particle 35 m up the street: a wrong lock
    errs = [_err_m(pf.step(_epoch(canyon, k, STREET_EAST_M, 0.0, (0.0, 0.0), rng)), STREET_EAST_M, 0.0)
            for k in range(1, 9)]
    assert max(errs[4:]) < 3.0, errs


def test_the_geoid_matches_ngas_test_values() -> None:
    """NGA's EGM96 test points (spherical harmonics to degree 360): the 30-minute grid within 0.3 m."""
    pts = [(38.6281550, 269.7791550, -31.628), (-14.6212170, 305.0211140, -2.969), (46.8743190, 102.4487290, -43.575),
           (-23.6174460, 133.8747120, 15.871), (38.6254730, 359.9995000, 50.066), (-0.4667440, 0.0023000, 17.329)]
    for lat, lon, n in pts:
        assert geoid_undulation_m(lat, lon) == pytest.approx(n, abs=0.3)
    assert np.allclose(geoid_undulation_m(np.array([22.30, 35.68]), np.array([114.18, 139.77])), [-2.2, 36.7], atol=0.4)
    assert geoid_undulation_m(10.0, -170.0) == pytest.approx(geoid_undulation_m(10.0, 190.0))
    with pytest.raises(Exception, match="latitude"):
        geoid_undulation_m(91.0, 0.0)


def test_the_height_offset_comes_from_the_option_the_archive_or_the_datum() -> None:
    assert height_offset_prior({"height_datum": "msl"}, 35.68, 139.77).offset_m == pytest.approx(36.7, abs=0.4)
    assert height_offset_prior({"height_datum": "ellipsoidal"}, 35.68, 139.77).offset_m == 0.0
    unknown = height_offset_prior({}, 35.68, 139.77)
    assert unknown.estimable and unknown.offset_m == pytest.approx(36.7, abs=0.4) and "unknown" in unknown.source
    rec = height_offset_prior({"height_datum": "msl", "height_offset_m": 3.0}, 35.68, 139.77)
    assert (rec.offset_m, rec.estimable) == (3.0, False)
    given = height_offset_prior({"height_offset_m": 3.0}, 35.68, 139.77, given_m=-1.5)
    assert (given.offset_m, given.estimable) == (-1.5, False)


class _Relabelled:
    """A tile source with another archive's tiles and other metadata."""

    def __init__(self, tiles, metadata: dict) -> None:  # type: ignore[no-untyped-def]
        self.tiles, self.metadata, self.scheme = tiles, metadata, tiles.scheme

    def get_decoded(self, tile):  # type: ignore[no-untyped-def]
        return self.tiles.get_decoded(tile)


def test_matching_resolves_the_height_offset_from_the_archive(canyon) -> None:
    """The canyon archive declares ellipsoidal heights (offset 0); labelled MSL, an automatic offset is the geoid
    where the epochs are, and fixes carry ellipsoidal heights either way."""
    rng = np.random.default_rng(9)
    ep = _epoch(canyon, 0, STREET_EAST_M, 0.0, (0.0, 0.0), rng)
    assert canyon.metadata.get("height_datum") == "ellipsoidal"
    assert with_height_offset(MatchConfig(), canyon, [ep])[0].calibration.height_offset_m == 0.0
    msl = _Relabelled(canyon, {**canyon.metadata, "height_datum": "msl"})
    cfg, ho = with_height_offset(MatchConfig(), msl, [ep])
    n = geoid_undulation_m(LAT0, LON0)
    assert cfg.calibration.height_offset_m == pytest.approx(n, abs=0.01) and "EGM96" in ho.source
    assert match_epoch(ep, canyon).h_m == pytest.approx(1.5, abs=0.6)
    assert match_epoch(ep, msl).h_m == pytest.approx(1.5 + n, abs=0.6)
    assert match_epoch(ep, msl, MatchConfig(height_offset_m=10.0)).h_m == pytest.approx(11.5, abs=0.6)


def test_smoother_windows_bound_what_it_keeps(canyon, monkeypatch: pytest.MonkeyPatch) -> None:
    """The smoother streams: with small windows it gives the same fixes (within centimetres: each window's
    backward pass sees its lookahead) and never keeps more than window + lag epochs."""
    import shadowmatch.core.match.filters as flt

    eps, _ = _track(canyon, seed=11)
    cfg = MatchConfig(motion="drive", calibrate="off")
    whole = match_epochs(eps, canyon, cfg)
    kept_max = 0
    real = flt._backward

    def spy(kept, emit, config, tiles):  # type: ignore[no-untyped-def]
        nonlocal kept_max
        kept_max = max(kept_max, len(kept))
        assert all(not r.es.cands.tiles for r in kept if r.es is not None)  # no decoded tile is kept
        return real(kept, emit, config, tiles)

    monkeypatch.setattr(flt, "SMOOTHER_WINDOW", 20)
    monkeypatch.setattr(flt, "SMOOTHER_LAG", 15)
    monkeypatch.setattr(flt, "_backward", spy)
    parts = match_epochs(eps, canyon, cfg)
    assert kept_max <= 35
    d = [math.hypot(*geodetic_to_enu(a.lat_deg, a.lon_deg, 0.0, b.lat_deg, b.lon_deg, 0.0)[:2])
         for a, b in zip(whole, parts, strict=True) if a.ok and b.ok]
    assert len(d) == len(eps) and float(np.median(d)) < 0.05 and max(d) < 1.0


def test_griddensity_from_cells_keeps_the_mass_of_thinned_cells() -> None:
    d = GridDensity.from_cells(np.array([0, 2]), np.array([0, 0]), np.log(np.array([0.25, 0.75])))
    m = d.moved((0.0, 0.0), 1.0)
    p = np.exp(m.lp)
    assert p.sum() > 0 and (p[:, : p.shape[1] // 2].sum() < p[:, p.shape[1] // 2:].sum())


def test_the_reader_counts_what_a_tile_holds_once_matched(canyon_path) -> None:
    """A tile grows when matching expands it (its sky); the reader measures it again at each use, so its byte
    budget bounds what the decoded tiles really hold."""
    from shadowmatch.core.match.visibility import tile_sky
    from shadowmatch.core.tiles.archive import ArchiveReader, decoded_tile_bytes

    with ArchiveReader(canyon_path, cache_bytes=None) as r:
        t0 = r.tile_ids()[0]
        tile = r.get_decoded(t0)
        assert tile is not None
        before = r.cache_bytes
        sky = tile_sky(tile)
        assert decoded_tile_bytes(tile) == before + sky.full_t.nbytes + sky.reduced_t.nbytes
        assert r.get_decoded(t0) is tile and r.cache_bytes == decoded_tile_bytes(tile)
        assert "el_deg" not in tile.__dict__  # the sky's azimuth-major copy is the only expanded boundary
    with ArchiveReader(canyon_path, cache_bytes=decoded_tile_bytes(tile) + 1) as r:
        ids = r.tile_ids()
        for t in ids:
            d = r.get_decoded(t)
            assert d is not None
            tile_sky(d)
            r.get_decoded(t)  # counted again, now expanded
        assert r.cache_len <= 2 and r.cache_bytes <= 2 * decoded_tile_bytes(tile)
