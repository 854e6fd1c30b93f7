"""The per-epoch likelihood: candidates about the search origin, each satellite's predicted visibility at
each candidate, and the scheme's score and log-likelihood over the candidates.

One epoch: take the epoch's initial fix as the search origin; gather the candidates in the search area
(a circle, or an ellipse stretched across the street) from every tile it touches
(:mod:`~shadowmatch.core.match.candidates`); predict each usable satellite's visibility at each candidate
(:mod:`~shadowmatch.core.match.visibility`); score (:mod:`~shadowmatch.core.match.scoring`); optionally add the
initial fix as a Gaussian prior (its along-street information). Estimates, filters and the Gauss–Newton
variant all start from the :class:`EpochScores` computed here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, Bool
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.candidates import CandidateSet, Region, SearchArea, gather_regions
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.ranging import (
    CLOCK_GROUP,
    RangingData,
    clock_offsets,
    log_emg,
    log_gauss,
    pr_sigma_m,
    ranging_residuals,
)
from shadowmatch.core.match.schemes import SatView
from shadowmatch.core.match.scoring import score_from_masks
from shadowmatch.core.match.street import StreetFrame, street_axis_from_cov, street_axis_from_skymask
from shadowmatch.core.match.uncertainty import ellipse_from_cov
from shadowmatch.core.match.visibility import usable_satellites
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import TileSource

__all__ = ["EpochScores", "prior_loglik", "score_epoch"]


@dataclass
class EpochScores:
    """Everything computed for one epoch before the position estimate (also what plots need).

    ``cands``: the candidates; ``score`` (n,) the scheme's score; ``loglik`` (n,) the log-likelihood
    used for estimates and filters (prior included when configured); ``sat`` the epoch's satellite
    arrays with ``use`` (scored) and ``obs_class``; ``street_azimuth_deg`` the street axis [0, 180).
    """

    epoch: Epoch
    origin_lat_deg: float
    origin_lon_deg: float
    cands: CandidateSet
    score: F64
    loglik: F64
    sat: dict[str, NDArray[Any]]
    n_satellites: int
    street_azimuth_deg: float | None
    threshold_dbhz: float | None
    reason: str | None = None
    search_radius_m: float | None = None

    @property
    def ok(self) -> bool:
        return self.reason is None


def _sat_arrays(epoch: Epoch) -> dict[str, NDArray[Any]]:
    """``az_deg``, ``el_deg``, ``cn0_dbhz`` (NaN if unknown), ``pr_m`` (corrected pseudorange, NaN if none)
    float64 (n_sat,), ``sat_ecef_m`` (n_sat, 3) (NaN if unknown), ``tracked`` bool and ``constellation``
    '<U1' (n_sat,)."""
    s = epoch.satellites
    n = len(s)
    return {
        "az_deg": np.fromiter((o.az_deg for o in s), dtype=np.float64, count=n),
        "el_deg": np.fromiter((o.el_deg for o in s), dtype=np.float64, count=n),
        "cn0_dbhz": np.fromiter((np.nan if o.cn0_dbhz is None else o.cn0_dbhz for o in s), dtype=np.float64, count=n),
        "tracked": np.fromiter((o.tracked for o in s), dtype=bool, count=n),
        "constellation": np.array([o.constellation.value for o in s], dtype="<U1"),
        "pr_m": np.fromiter((np.nan if o.pr_corrected_m is None or o.sat_ecef_m is None else o.pr_corrected_m
                             for o in s), dtype=np.float64, count=n),
        "sat_ecef_m": np.array([o.sat_ecef_m if o.sat_ecef_m is not None else (np.nan,) * 3 for o in s],
                               dtype=np.float64).reshape(n, 3),
    }


def ranging_data(config: MatchConfig, a: dict[str, NDArray[Any]], use: Bool) -> RangingData | None:
    """The scored satellites with corrected pseudoranges (:class:`RangingData`; indices into the scored
    ones), or None when ranging is off or fewer than 4 of them have one."""
    if config.ranging.mode == "off":
        return None
    pr = a["pr_m"][use]
    ok = np.isfinite(pr) & a["tracked"][use]
    if ok.sum() < 4:
        return None
    idx = np.flatnonzero(ok)
    const = a["constellation"][use][idx]
    group = np.array([CLOCK_GROUP.get(str(c), 5) for c in const], dtype=np.int64)
    sigma = pr_sigma_m(a["el_deg"][use][idx], a["cn0_dbhz"][use][idx], config.ranging.pr_sigma0_m, config.ranging.pr_cn0_ref_dbhz)
    if config.ranging.pr_sigma_factors:
        sigma = sigma * np.array([config.ranging.pr_sigma_factors.get(str(c), 1.0) for c in const])
    return RangingData(idx, a["sat_ecef_m"][use][idx], pr[idx], group, sigma)


def _view(a: dict[str, NDArray[Any]], use: Bool) -> SatView:
    """The satellites ``use`` selects, as a scheme sees them."""
    return SatView(a["az_deg"][use], a["el_deg"][use], a["cn0_dbhz"][use], a["tracked"][use], a["constellation"][use])


def _street_axis(config: MatchConfig, epoch: Epoch | None, cands: CandidateSet, origin_en: tuple[float, float]) -> float | None:
    if config.search.street_azimuth_deg is not None:
        return config.search.street_azimuth_deg % 180.0
    fix = epoch.fix if epoch is not None else None
    if fix is not None and fix.cov_en_m2 is not None and config.search.street_axis in ("auto", "covariance"):
        s1, s2, _ = ellipse_from_cov(np.asarray(fix.cov_en_m2))
        if config.search.street_axis == "covariance" or s1 > 1.3 * s2:
            return street_axis_from_cov(np.asarray(fix.cov_en_m2))
    if len(cands) == 0:
        return None
    d2 = (cands.east_m - origin_en[0]) ** 2 + (cands.north_m - origin_en[1]) ** 2
    near = np.argsort(d2)[: min(25, len(d2))]
    sub = cands.subset(near)
    el = np.concatenate([sky.full_t[:, sub.rows[sub.tile_of == k]].T for k, sky in enumerate(sub.skies)])
    return street_axis_from_skymask(el)


def prior_loglik(config: MatchConfig, epoch: Epoch, cands: CandidateSet, street_az: float | None) -> F64:
    """Log of a Gaussian about the initial fix (the candidates' origin) at each candidate (n,): the fix's
    covariance, else ``prior_along/across_sigma_m`` along/across the street axis."""
    fix = epoch.fix
    if fix is not None and fix.cov_en_m2 is not None:
        cov = np.asarray(fix.cov_en_m2, dtype=np.float64)
    else:
        frame = StreetFrame(street_az if street_az is not None else 0.0)
        cov = frame.covariance(config.prior.along_sigma_m, config.prior.across_sigma_m)
    inv = np.linalg.inv(cov)
    e, n = cands.east_m, cands.north_m
    return np.asarray(-0.5 * (inv[0, 0] * e * e + 2 * inv[0, 1] * e * n + inv[1, 1] * n * n), dtype=np.float64)


def _ranging_terms(cfg: MatchConfig, rd: RangingData, v: F64, los_clock: Bool, pbb: NDArray[np.float32],
                   p_los: F64 | None) -> F64:
    """Σ over the ranging satellites of ``log[P_BB P N(d) + (1 − P_BB)(1 − P) EMG(d)]`` per candidate (n,),
    plus the clock integration factor, from residuals ``v`` (n, m), the satellites each candidate takes as
    line of sight for its clock ``los_clock`` (n, m) and ``pbb`` (n, m) or (1, m) float32."""
    b, log_fac = clock_offsets(v, los_clock, rd.group, rd.sigma_m)
    d = (v - b).astype(np.float32)  # residuals of tens of metres: float32 is exact enough, and twice as fast
    sig = rd.sigma_m.astype(np.float32)[None, :]
    pc = (p_los if p_los is not None else np.full(len(rd), 0.5)).astype(np.float32)[None, :]
    l_los = log_gauss(d, sig)
    l_los += np.log(pbb * pc)
    l_nlos = log_emg(d, sig, cfg.ranging.nlos_delay_m)
    l_nlos += np.log((1.0 - pbb) * (1.0 - pc))
    total = np.logaddexp(l_los, l_nlos, out=l_los).sum(axis=1, dtype=np.float64)
    return np.asarray(total + log_fac, dtype=np.float64)


def _residuals(cfg: MatchConfig, rd: RangingData, c: CandidateSet, rows: slice, h_model_m: F64, lat0: float,
               lon0: float) -> F64:
    """Ranging residuals (n, m) at candidates ``rows`` of ``c`` with model-datum heights ``h_model_m`` (n,)."""
    h_ell = h_model_m + (cfg.calibration.height_offset_m or 0.0)
    h0 = float(np.median(h_ell)) if len(h_ell) else 0.0
    return ranging_residuals(rd, lat0, lon0, h0, c.east_m[rows], c.north_m[rows], h_ell - h0)


def _ranging_loglik(
    cfg: MatchConfig,
    rd: RangingData,
    cands: CandidateSet,
    a_red: Bool,
    a_full: Bool,
    lat0: float,
    lon0: float,
    p_los: F64 | None,
) -> F64:
    """Σ over the ranging satellites of ``log[P_BB P N(d) + (1 − P_BB)(1 − P) EMG(d)]`` per covered candidate
    (n_covered,), plus the clock integration factor (:mod:`shadowmatch.core.match.ranging`); ``p_los`` (m,) the C/N0
    evidence (None: the discrete schemes, which use the prediction alone)."""
    nc = cands.n_covered
    v = _residuals(cfg, rd, cands, slice(0, nc), cands.h_m[:nc], lat0, lon0)
    vis = a_full[rd.index, :nc].T  # (n, m) predicted in line of sight
    red = a_red[rd.index, :nc].T
    pd = cfg.scoring.p_min if cfg.scoring.p_diffracted is None else cfg.scoring.p_diffracted
    code = vis.astype(np.int8)
    code += red  # 0 blocked, 1 diffracted, 2 visible
    bb = np.array([cfg.scoring.p_min, pd, cfg.scoring.p_max], dtype=np.float32)
    return _ranging_terms(cfg, rd, v, vis, bb[code], p_los)


def _state_shares(a_red: Bool, a_full: Bool, n_covered: int) -> F64:
    """(n_sat, 3): the share of the covered candidates that predict each satellite blocked, diffracted, visible
    (½, 0, ½ without covered candidates): the sky an uncovered cell is given, the area's average."""
    if n_covered == 0:
        out = np.zeros((a_full.shape[0], 3))
        out[:, 0] = out[:, 2] = 0.5
        return out
    vis = a_full[:, :n_covered].mean(axis=1, dtype=np.float64)
    red = a_red[:, :n_covered].mean(axis=1, dtype=np.float64)
    return np.stack([1.0 - red, red - vis, vis], axis=1)


def uncovered_height_m(cfg: MatchConfig, epoch: Epoch, cands: CandidateSet) -> float:
    """The model-datum height [m] given to uncovered cells (no model there): the covered candidates' median,
    else the initial fix's ellipsoidal height brought into the model datum, else the antenna height."""
    nc = cands.n_covered
    if nc:
        return float(np.median(cands.h_m[:nc]))
    if epoch.fix is not None and epoch.fix.h_m is not None:
        return float(epoch.fix.h_m) - (cfg.calibration.height_offset_m or 0.0)
    return float(cfg.antenna_height_m() or 1.5)


def score_epoch(
    epoch: Epoch,
    tiles: TileSource,
    config: MatchConfig | None = None,
    *,
    origin: tuple[float, float] | None = None,
    radius_m: float | None = None,
    also: tuple[float, float, float] | None = None,
    thin_step: int = 1,
    uncovered: bool | None = None,
) -> EpochScores:
    """Candidates, scores and log-likelihoods for one epoch.

    ``origin``: (lat, lon) [deg] of the search centre (default: the epoch's initial fix);
    ``radius_m``: overrides the search radius (default: from the initial fix's covariance,
    :meth:`~shadowmatch.core.match.options.SearchOptions.radius_for`); ``also``: (lat, lon [deg], radius [m]) of
    a second circle whose candidates join the search, however far away (a filter's prediction beside the
    initial fix); ``thin_step``: outside that second circle (or everywhere, without one) keep only every
    ``thin_step``-th grid cell east and north (a filter's coarse watch over the rest of the search area, where
    it would find a lost track again; the coarse grid of self-calibration); ``uncovered``: also score the cells
    of tiles the archive does not hold (default: ``config.search.uncovered_cells``), with the area's average sky.
    """
    cfg = config or MatchConfig()
    a = _sat_arrays(epoch)
    empty = CandidateSet(0.0, 0.0, *(np.zeros(0),) * 3, *(np.zeros(0, dtype=np.int64),) * 4)

    def fail(reason: str, lat: float = 0.0, lon: float = 0.0, n_sat: int = 0) -> EpochScores:
        return EpochScores(epoch, lat, lon, empty, np.zeros(0), np.zeros(0), a, n_sat, None, None, reason)

    if origin is None:
        if epoch.fix is None:
            return fail("no initial fix: shadow matching needs a conventional position to search around")
        origin = (epoch.fix.lat_deg, epoch.fix.lon_deg)
    lat0, lon0 = float(origin[0]), float(origin[1])
    scorer = cfg.scoring.scorer
    use = usable_satellites(a["el_deg"], cfg.scoring.elevation_mask_deg)
    use &= scorer.uses_satellite(_view(a, np.ones(len(use), dtype=bool)), cfg)
    n_sat = int(use.sum())
    a["use"] = use
    if n_sat < cfg.scoring.min_satellites:
        return fail(
            f"{n_sat} usable satellites above the {cfg.scoring.elevation_mask_deg:g}° mask, {cfg.scoring.min_satellites} needed",
            lat0, lon0, n_sat,
        )
    with_uncovered = cfg.search.uncovered_cells if uncovered is None else uncovered
    r = float(radius_m if radius_m is not None else cfg.search.radius_for(epoch.fix.cov_matrix_m2() if epoch.fix else None))
    along = cfg.search.along_extent_m(r)
    extent = cfg.search.reach_m(r)
    regions = [Region(lat0, lon0, SearchArea.circle(extent), thin_step)]
    if also is not None:
        regions.append(Region(float(also[0]), float(also[1]), SearchArea.circle(float(also[2]))))
    cands = gather_regions(
        tiles, lat0, lon0, regions,
        diffraction_el_deg=cfg.scoring.diffraction_el_deg, diffraction_az_deg=cfg.scoring.diffraction_az_deg, max_tiles=cfg.search.max_tiles,
        antenna_height_m=cfg.antenna_height_m(), uncovered=with_uncovered,
    )
    if cands.n_covered == 0:
        why = "outside the archive's coverage" if len(cands) else "outside the archive's coverage or all indoors"
        return fail(f"no candidates in the search area about the initial fix ({why})", lat0, lon0, n_sat)
    street_az = _street_axis(cfg, epoch, cands.covered_only(), (0.0, 0.0))
    if cfg.search.shape == "street":
        area = SearchArea(r, along, street_az if street_az is not None else 0.0)
        keep = area.contains(cands.east_m, cands.north_m)
        if also is not None:
            ae, an, _ = geodetic_to_enu(also[0], also[1], 0.0, lat0, lon0, 0.0)
            keep |= (cands.east_m - float(ae)) ** 2 + (cands.north_m - float(an)) ** 2 <= also[2] ** 2
        cands = cands.subset(keep)
        if len(cands) == 0:
            return fail("no candidates in the street-shaped search area", lat0, lon0, n_sat)
    nc = cands.n_covered
    if nc < len(cands):
        cands.h_m[nc:] = uncovered_height_m(cfg, epoch, cands)
    sats = _view(a, use)
    a_red, a_full = cands.masks(sats.az_deg, sats.el_deg)
    shares = _state_shares(a_red, a_full, nc) if nc < len(cands) else None
    rd = ranging_data(cfg, a, use)
    a["ranging"] = np.zeros(len(use), dtype=bool)
    if rd is not None:
        a["ranging"][np.flatnonzero(use)[rd.index]] = True
    st = scorer.table(sats, cfg)
    table = st.table
    thr = st.threshold_dbhz
    if st.obs_class is not None:
        full_oc = np.full(len(use), -1, dtype=np.int64)
        full_oc[use] = st.obs_class
        a["obs_class"] = full_oc
    p_rd: F64 | None = None
    if scorer.probabilistic and rd is not None:
        table = table.copy()
        table[rd.index] = 0.0  # these satellites enter through the joint ranging term below
        p_rd = st.p_los[rd.index] if st.p_los is not None else None
    score = score_from_masks(table, a_red, a_full)
    if shares is not None:  # uncovered cells: the area's predictions, mixed (log-likelihoods) or expected (scores)
        score[nc:] = (float(np.sum(np.log(np.sum(shares * np.exp(table), axis=1)))) if scorer.probabilistic
                      else float(np.sum(shares * table)))
    loglik = score.copy() if scorer.probabilistic else cfg.scoring.score_temperature * score
    if rd is not None:
        loglik[:nc] += _ranging_loglik(cfg, rd, cands, a_red, a_full, lat0, lon0, p_rd)
        if shares is not None:
            pd = cfg.scoring.p_min if cfg.scoring.p_diffracted is None else cfg.scoring.p_diffracted
            pbb = (shares[rd.index] @ np.array([cfg.scoring.p_min, pd, cfg.scoring.p_max])).astype(np.float32)[None, :]
            pc = p_rd if p_rd is not None else np.full(len(rd), 0.5)
            los = np.broadcast_to(pbb * pc >= (1.0 - pbb) * (1.0 - pc), (len(cands) - nc, len(rd)))
            v = _residuals(cfg, rd, cands, slice(nc, None), cands.h_m[nc:], lat0, lon0)
            loglik[nc:] += _ranging_terms(cfg, rd, v, np.ascontiguousarray(los), pbb, p_rd)
    if cfg.prior.mode == "initial":
        loglik = loglik + prior_loglik(cfg, epoch, cands, street_az)
    return EpochScores(epoch, lat0, lon0, cands, score, loglik, a, n_sat, street_az, thr, search_radius_m=extent)
