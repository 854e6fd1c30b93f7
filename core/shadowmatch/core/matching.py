"""Shadow matching: the entry points that the CLI, the server and the client SDK call.

::

    from shadowmatch.core.matching import MatchConfig, match_epoch, match_epochs
    fix = match_epoch(epoch, archive)                      # one epoch, default config (SS33)
    fixes = match_epochs(epochs, archive, MatchConfig(scheme="prob", filter="grid"))

One epoch (DESIGN.md §1): take the epoch's initial fix as the search origin; gather the candidates in
the search area (a circle, or an ellipse stretched across the street) from every tile it touches;
predict each usable satellite's visibility at each candidate (:mod:`visibility`); score
(:mod:`scoring`); optionally add the initial fix as a Gaussian prior (its along-street information);
estimate the position with its uncertainty (:mod:`positioning`); the ``gn`` scheme then refines the
position by Gauss–Newton on the smoothed probabilistic objective (Ng et al. 2021). Over epochs,
:mod:`filtering` runs a grid Bayes or particle filter on the same per-epoch likelihoods.

Bad luck (no initial fix, too few satellites above the mask, no candidates near the fix) gives a
:class:`Fix` with ``ok=False`` and a ``reason``; only invalid input raises (:class:`InputError`).

**Default scheme: ``prob``** (Ng et al. 2021, with untracked satellites included at
``p_untracked = 0.1`` and the shipped u-blox C/N0 fit). Chosen on measurements
(``benchmarks/accuracy.py``, docs/matching.md): it was the most robust single-epoch scheme both on the
simulated footpath sites and on the real Tsim Sha Tsui recording, and with a filter or the initial-fix
prior it gave the best results of all; SS33 (the 2013 paper's best) suffers from weak NLOS reflections
that it rewards in the diffraction zone, and its 40 dB-Hz split is receiver-specific too. Every
scheme is one option away (``scheme='ss33'``); ``cn0_model`` takes a receiver's own fit
(``shadowmatch fit-cn0``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from shadowmatch.core.archive import TileSource
from shadowmatch.core.errors import InputError, MatchError
from shadowmatch.core.fix import Fix, Quality
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.core.observations import Epoch
from shadowmatch.core.positioning import (
    CandidateSet,
    Estimate,
    SearchArea,
    ellipse_from_cov,
    estimate_position,
    gather_candidates,
    radius95_m,
    street_axis_from_cov,
    street_axis_from_skymask,
)
from shadowmatch.core.scoring import (
    CN0Model,
    default_cn0_model,
    observation_classes,
    prob_table,
    scheme_matrix,
    score_from_masks,
    table_from_matrix,
)
from shadowmatch.core.visibility import azimuth_bins, usable_satellites

__all__ = [
    "EpochScores",
    "MatchConfig",
    "MatchError",
    "fix_from_estimate",
    "match_epoch",
    "match_epochs",
    "score_epoch",
]

F64 = NDArray[np.float64]
Scheme = Literal["ss22", "ss23", "ss32", "ss33", "prob", "gn"]


class MatchConfig(BaseModel):
    """Everything that steers matching. Angles [deg], distances [m], C/N0 [dB-Hz], speeds [m/s]."""

    model_config = ConfigDict(extra="forbid", validate_assignment=True)

    scheme: Scheme = Field(default="prob", description="scoring scheme (see the module docstring for the default)")
    score_matrix: list[list[float]] | None = Field(
        default=None,
        description="own discrete matrix (rows: not tracked[/weak]/strong, cols: invisible[/diffracted]/visible); "
        "overrides the scheme's table (not with 'prob'/'gn')",
    )
    cn0_threshold_dbhz: float | Literal["auto"] = Field(
        default=40.0, description="weak/strong split; 'auto': median C/N0 of the epoch's tracked satellites"
    )
    radius_m: float = Field(default=30.0, ge=1.0, le=500.0, description="search radius (across the street)")
    search: Literal["circle", "street"] = "circle"
    along_radius_m: float | None = Field(
        default=None, ge=1.0, le=500.0, description="street search: half-length along the street (default radius/3)"
    )
    street_axis: Literal["auto", "skymask", "covariance"] = Field(
        default="auto", description="where the street axis comes from ('auto': covariance if anisotropic, else skymask)"
    )
    street_azimuth_deg: float | None = Field(default=None, ge=0.0, lt=360.0, description="a known street axis")
    elevation_mask_deg: float = Field(default=10.0, ge=0.0, le=60.0)
    diffraction_el_deg: float = Field(default=3.0, ge=0.0, le=20.0)
    diffraction_az_deg: float = Field(default=3.0, ge=0.0, le=20.0)
    estimator: Literal["auto", "top_mean", "weighted", "max"] = Field(
        default="auto", description="'auto': top_mean for discrete schemes, weighted for prob/gn"
    )
    top_tolerance: float = Field(default=1e-6, ge=0.0, le=100.0, description="scores this close to the top tie")
    score_temperature: float = Field(
        default=1.0, gt=0.0, le=100.0, description="discrete schemes: log-likelihood = temperature · score"
    )
    prior: Literal["none", "initial"] = Field(
        default="none", description="'initial': multiply by a Gaussian about the initial fix (along-street info)"
    )
    prior_across_sigma_m: float = Field(default=15.0, gt=0.0, le=1000.0)
    prior_along_sigma_m: float = Field(default=5.0, gt=0.0, le=1000.0)
    # probabilistic scheme (Ng et al. 2021)
    cn0_model: CN0Model | None = Field(default=None, description="P(LOS | C/N0); default: the shipped smartLoc fit")
    p_max: float = Field(default=0.85, gt=0.5, lt=1.0, description="P_BB where predicted LOS")
    p_min: float = Field(default=0.15, gt=0.0, lt=0.5, description="P_BB where predicted blocked")
    p_diffracted: float | None = Field(default=None, gt=0.0, lt=1.0, description="P_BB in the diffraction zone")
    p_untracked: float | None = Field(
        default=0.1, gt=0.0, lt=1.0,
        description="P_C/N0 of untracked satellites (None: leave them out, as Ng et al. did)",
    )
    # Gauss–Newton variant
    gn_alpha_per_deg: float = Field(default=0.3, gt=0.0, le=10.0, description="tanh steepness α [1/deg]")
    gn_max_iter: int = Field(default=20, ge=1, le=200)
    gn_start: Literal["initial", "candidate"] = Field(default="initial", description="start of the iteration")
    # time filtering
    filter: Literal["none", "grid", "particle"] = "none"
    motion: Literal["static", "walk", "drive"] = Field(default="walk", description="filter motion model")
    speed_sigma_mps: float | None = Field(
        default=None, ge=0.0, le=100.0, description="random-walk speed σ (default: static 0.05, walk 1.5, drive 8)"
    )
    n_particles: int = Field(default=2000, ge=50, le=100_000)
    filter_reset_gap_s: float = Field(default=30.0, gt=0.0, description="restart the filter after a longer gap")
    filter_use_initial: bool = Field(
        default=True,
        description="filters: also update with the initial fix as a Gaussian measurement (its along-street "
        "information; covariance from the fix, else prior_along/across_sigma_m)",
    )
    seed: int = 0
    # misc
    min_satellites: int = Field(default=4, ge=1, le=100, description="usable satellites needed for a fix")
    height_offset_m: float = Field(
        default=0.0, ge=-200.0, le=200.0, description="added to candidate heights (model datum → ellipsoidal)"
    )
    max_tiles: int = Field(default=64, ge=1, le=4096)

    @field_validator("cn0_threshold_dbhz")
    @classmethod
    def _thr(cls, v: float | str) -> float | str:
        if isinstance(v, float | int) and not (0.0 <= float(v) <= 70.0):
            raise ValueError(f"cn0_threshold_dbhz must be in [0, 70] dB-Hz or 'auto', got {v}")
        return v

    @model_validator(mode="after")
    def _check(self) -> MatchConfig:
        if self.score_matrix is not None:
            if self.scheme in ("prob", "gn"):
                raise ValueError("score_matrix applies to the discrete schemes, not to 'prob' or 'gn'")
            try:
                scheme_matrix(None, self.score_matrix)
            except InputError as exc:
                raise ValueError(str(exc)) from None
        if self.p_min >= self.p_max:
            raise ValueError("p_min must be below p_max")
        return self

    @property
    def is_probabilistic(self) -> bool:
        return self.scheme in ("prob", "gn")

    def resolved_estimator(self) -> Literal["top_mean", "weighted", "max"]:
        if self.estimator != "auto":
            return self.estimator
        return "weighted" if self.is_probabilistic else "top_mean"

    def speed_sigma(self) -> float:
        if self.speed_sigma_mps is not None:
            return self.speed_sigma_mps
        return {"static": 0.05, "walk": 1.5, "drive": 8.0}[self.motion]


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

    @property
    def ok(self) -> bool:
        return self.reason is None


def _sat_arrays(epoch: Epoch) -> dict[str, NDArray[Any]]:
    """``az_deg``, ``el_deg``, ``cn0_dbhz`` (NaN if unknown) float64 and ``tracked`` bool, each (n_sat,)."""
    s = epoch.satellites
    return {
        "az_deg": np.fromiter((o.az_deg for o in s), dtype=np.float64, count=len(s)),
        "el_deg": np.fromiter((o.el_deg for o in s), dtype=np.float64, count=len(s)),
        "cn0_dbhz": np.fromiter((np.nan if o.cn0_dbhz is None else o.cn0_dbhz for o in s), dtype=np.float64, count=len(s)),
        "tracked": np.fromiter((o.tracked for o in s), dtype=bool, count=len(s)),
    }


def _threshold(config: MatchConfig, cn0: F64, tracked: NDArray[np.bool_]) -> float:
    if config.cn0_threshold_dbhz == "auto":
        c = cn0[tracked & np.isfinite(cn0)]
        return float(np.median(c)) if len(c) else 40.0
    return float(config.cn0_threshold_dbhz)


def _street_axis(config: MatchConfig, epoch: Epoch | None, cands: CandidateSet, origin_en: tuple[float, float]) -> float | None:
    if config.street_azimuth_deg is not None:
        return config.street_azimuth_deg % 180.0
    fix = epoch.fix if epoch is not None else None
    if fix is not None and fix.cov_en_m2 is not None and config.street_axis in ("auto", "covariance"):
        s1, s2, _ = ellipse_from_cov(np.asarray(fix.cov_en_m2))
        if config.street_axis == "covariance" or s1 > 1.3 * s2:
            return street_axis_from_cov(np.asarray(fix.cov_en_m2))
    if len(cands) == 0:
        return None
    d2 = (cands.east_m - origin_en[0]) ** 2 + (cands.north_m - origin_en[1]) ** 2
    near = np.argsort(d2)[: min(25, len(d2))]
    sub = cands.subset(near)
    el = np.concatenate([sky.full_t[:, sub.rows[sub.tile_of == k]].T for k, sky in enumerate(sub.skies)])
    return street_axis_from_skymask(el)


def _prior_loglik(config: MatchConfig, epoch: Epoch, cands: CandidateSet, street_az: float | None) -> F64:
    fix = epoch.fix
    if fix is not None and fix.cov_en_m2 is not None:
        cov = np.asarray(fix.cov_en_m2, dtype=np.float64)
    else:
        th = math.radians(street_az if street_az is not None else 0.0)
        ua = np.array([math.sin(th), math.cos(th)])
        uc = np.array([ua[1], -ua[0]])
        cov = (config.prior_along_sigma_m**2) * np.outer(ua, ua) + (config.prior_across_sigma_m**2) * np.outer(uc, uc)
    inv = np.linalg.inv(cov)
    e, n = cands.east_m, cands.north_m
    return np.asarray(-0.5 * (inv[0, 0] * e * e + 2 * inv[0, 1] * e * n + inv[1, 1] * n * n), dtype=np.float64)


def score_epoch(
    epoch: Epoch,
    tiles: TileSource,
    config: MatchConfig | None = None,
    *,
    origin: tuple[float, float] | None = None,
    radius_m: float | None = None,
) -> EpochScores:
    """Candidates, scores and log-likelihoods for one epoch.

    ``origin``: (lat, lon) [deg] of the search centre (default: the epoch's initial fix);
    ``radius_m``: overrides the config's search radius (filters widen it when uncertain).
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
    use = usable_satellites(a["el_deg"], cfg.elevation_mask_deg)
    if cfg.scheme in ("prob", "gn") and cfg.p_untracked is None:
        use &= a["tracked"] & np.isfinite(a["cn0_dbhz"])
    n_sat = int(use.sum())
    a["use"] = use
    if n_sat < cfg.min_satellites:
        return fail(
            f"{n_sat} usable satellites above the {cfg.elevation_mask_deg:g}° mask, {cfg.min_satellites} needed",
            lat0, lon0, n_sat,
        )
    r = float(radius_m if radius_m is not None else cfg.radius_m)
    along = cfg.along_radius_m if cfg.along_radius_m is not None else r / 3.0
    extent = max(r, along) if cfg.search == "street" else r
    cands = gather_candidates(
        tiles, lat0, lon0, SearchArea.circle(extent),
        diffraction_el_deg=cfg.diffraction_el_deg, diffraction_az_deg=cfg.diffraction_az_deg, max_tiles=cfg.max_tiles,
    )
    if len(cands) == 0:
        return fail(f"no candidates within {extent:g} m of the initial fix (outside the archive or all indoors)",
                    lat0, lon0, n_sat)
    street_az = _street_axis(cfg, epoch, cands, (0.0, 0.0))
    if cfg.search == "street":
        area = SearchArea(r, along, street_az if street_az is not None else 0.0)
        cands = cands.subset(area.contains(cands.east_m, cands.north_m))
        if len(cands) == 0:
            return fail("no candidates in the street-shaped search area", lat0, lon0, n_sat)
    az, el, cn0, tr = a["az_deg"][use], a["el_deg"][use], a["cn0_dbhz"][use], a["tracked"][use]
    a_red, a_full = cands.masks(az, el)
    thr: float | None = None
    if cfg.is_probabilistic:
        model = cfg.cn0_model or default_cn0_model()
        table, _ = prob_table(
            cn0, tr, model, p_max=cfg.p_max, p_min=cfg.p_min, p_diffracted=cfg.p_diffracted, p_untracked=cfg.p_untracked
        )
        score = score_from_masks(table, a_red, a_full)
        loglik = score.copy()
    else:
        m = scheme_matrix(cfg.scheme, cfg.score_matrix)
        thr = _threshold(cfg, cn0, tr) if m.shape[0] == 3 else None
        oc = observation_classes(tr, cn0, m.shape[0], thr if thr is not None else 40.0)
        full_oc = np.full(len(use), -1, dtype=np.int64)
        full_oc[use] = oc
        a["obs_class"] = full_oc
        score = score_from_masks(table_from_matrix(m, oc), a_red, a_full)
        loglik = cfg.score_temperature * score
    if cfg.prior == "initial":
        loglik = loglik + _prior_loglik(cfg, epoch, cands, street_az)
    return EpochScores(epoch, lat0, lon0, cands, score, loglik, a, n_sat, street_az, thr)


def _quality(r95: float, n_sat: int, n_cand: int) -> Quality:
    if n_cand < 2:
        return "poor"
    if r95 <= 5.0 and n_sat >= 6:
        return "good"
    if r95 <= 15.0:
        return "fair"
    return "poor"


def fix_from_estimate(
    es: EpochScores, est: Estimate, config: MatchConfig, *, filter_name: str = "none"
) -> Fix:
    """The :class:`Fix` of an estimate (offsets from ``es``'s origin) with its uncertainty."""
    lat, lon, _ = enu_to_geodetic(est.east_m, est.north_m, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0)
    cov = np.asarray(est.cov_en_m2, dtype=np.float64)
    s1, s2, az = ellipse_from_cov(cov)
    r95 = radius95_m(cov)
    fix = es.epoch.fix
    return Fix(
        utc=es.epoch.utc,
        gps_millis=es.epoch.gps_millis,
        ok=True,
        lat_deg=float(lat),
        lon_deg=float(lon),
        h_m=float(est.h_m + config.height_offset_m),
        cov_en_m2=[[float(cov[0, 0]), float(cov[0, 1])], [float(cov[1, 0]), float(cov[1, 1])]],
        sigma_east_m=math.sqrt(max(cov[0, 0], 0.0)),
        sigma_north_m=math.sqrt(max(cov[1, 1], 0.0)),
        ellipse_semi_major_m=s1,
        ellipse_semi_minor_m=s2,
        ellipse_azimuth_deg=az,
        radius95_m=r95,
        n_candidates=len(es.cands),
        n_top=est.n_top,
        n_satellites=es.n_satellites,
        score=est.score,
        quality=_quality(r95, es.n_satellites, len(es.cands)),
        scheme=config.scheme if config.score_matrix is None else "custom",
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
        street_azimuth_deg=es.street_azimuth_deg,
    )


def failed_fix(epoch: Epoch, reason: str, config: MatchConfig, *, n_satellites: int = 0, filter_name: str = "none") -> Fix:
    """A :class:`Fix` with ``ok=False`` and the reason."""
    fix = epoch.fix
    return Fix(
        utc=epoch.utc,
        gps_millis=epoch.gps_millis,
        ok=False,
        reason=reason,
        n_satellites=n_satellites,
        scheme=config.scheme if config.score_matrix is None else "custom",
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
    )


# --- Gauss–Newton refinement (Ng et al. 2021) ------------------------------------------------------


def gauss_newton_refine(es: EpochScores, config: MatchConfig, start_en: tuple[float, float]) -> tuple[float, float, F64, int]:
    """Minimise Σ_s −log P_LOS,s(x) over the horizontal position x by Gauss–Newton.

    The boundary test is smooth: ``P_BB(x) = tanh(α(EL − atan(h / |d + Δd(x)|)))·τ + ½``, τ = (P_max −
    P_min)/2, with ``h`` and ``d`` the height and horizontal distance of the blocking edge at the
    satellite's azimuth, seen from the grid point nearest to x, and ``Δd(x) = −(x − p)·u`` the change of
    that distance when moving from the grid point p to x (``u``: unit vector towards the satellite's
    azimuth). Open-sky azimuths give P_BB = P_max. Returns (east, north, covariance (2, 2), iterations).
    """
    cands = es.cands
    a = es.sat
    use = a["use"]
    az = a["az_deg"][use]
    el = a["el_deg"][use]
    cn0 = a["cn0_dbhz"][use]
    tr = a["tracked"][use]
    model = config.cn0_model or default_cn0_model()
    p = np.where(tr & np.isfinite(cn0), model.p_los(np.nan_to_num(cn0, nan=0.0)), config.p_untracked or 0.5)
    tau = 0.5 * (config.p_max - config.p_min)
    mid = 0.5 * (config.p_max + config.p_min)
    alpha = config.gn_alpha_per_deg
    u = np.stack([np.sin(np.radians(az)), np.cos(np.radians(az))], axis=1)  # (n_sat, 2)
    bins = azimuth_bins(az, cands.n_az)
    x = np.array(start_en, dtype=np.float64)
    r_lim = max(cands.east_m.max() - cands.east_m.min(), cands.north_m.max() - cands.north_m.min())
    lam = 1e-3
    jtj = np.eye(2)
    it = 0
    deg = 180.0 / math.pi

    def evaluate(xv: F64) -> tuple[F64, F64]:
        j = cands.nearest(float(xv[0]), float(xv[1]))
        k = int(cands.tile_of[j])
        row = int(cands.rows[j])
        b_el = cands.skies[k].full_t[bins, row].astype(np.float64)
        d = np.asarray(cands.tiles[k].dist_m[row, bins], dtype=np.float64)
        open_sky = ~np.isfinite(d)
        dd = np.where(open_sky, 1.0, d)
        h = dd * np.tan(np.radians(b_el))
        off = xv - np.array([cands.east_m[j], cands.north_m[j]])
        big_d = np.maximum(np.abs(dd - u @ off), 0.5)
        beta = np.degrees(np.arctan2(h, big_d))
        zarg = alpha * (el - beta)
        th = np.tanh(zarg)
        pbb = np.where(open_sky, config.p_max, mid + tau * th)
        plos = pbb * p + (1.0 - pbb) * (1.0 - p)
        f = -np.log(np.maximum(plos, 1e-12))
        # ∂β/∂x = deg · h/(D² + h²) · u   (D decreases when moving towards the satellite's azimuth)
        dbeta = (deg * h / (big_d**2 + h**2))[:, None] * u
        dpbb = np.where(open_sky, 0.0, tau * alpha * (1.0 - th**2))[:, None] * (-dbeta)
        df = -((2.0 * p - 1.0) / np.maximum(plos, 1e-12))[:, None] * dpbb
        rr = np.sqrt(2.0 * np.maximum(f, 1e-12))
        jac = df / rr[:, None]
        return rr, jac

    r, jac = evaluate(x)
    cost = 0.5 * float(r @ r)
    for it in range(1, config.gn_max_iter + 1):  # noqa: B007
        jtj = jac.T @ jac
        g = jac.T @ r
        try:
            step = -np.linalg.solve(jtj + lam * np.eye(2) * max(1e-9, float(np.trace(jtj))), g)
        except np.linalg.LinAlgError:
            break
        n_step = float(np.hypot(*step))
        if n_step > 3.0:
            step *= 3.0 / n_step
        xn = x + step
        if float(np.hypot(*xn)) > r_lim:
            break
        rn, jn = evaluate(xn)
        cn = 0.5 * float(rn @ rn)
        if cn <= cost:
            x, r, jac, cost = xn, rn, jn, cn
            lam = max(lam / 3.0, 1e-6)
            if n_step < 0.01:
                break
        else:
            lam *= 5.0
            if lam > 1e6:
                break
    try:
        cov = np.linalg.inv(jtj + np.eye(2) * 1e-6)
    except np.linalg.LinAlgError:
        cov = np.eye(2) * r_lim**2
    cov = np.minimum(cov, np.eye(2) * r_lim**2 + (1 - np.eye(2)) * np.abs(cov).max())
    cov = 0.5 * (cov + cov.T) + np.eye(2) * cands.spacing_m**2 / 12.0
    return float(x[0]), float(x[1]), cov, it


def match_scored(es: EpochScores, config: MatchConfig) -> Fix:
    """The single-epoch :class:`Fix` of already scored candidates."""
    if not es.ok:
        return failed_fix(es.epoch, es.reason or "no solution", config, n_satellites=es.n_satellites)
    ranking = es.loglik if config.prior == "initial" else es.score
    est = estimate_position(es.cands, ranking, es.loglik, config.resolved_estimator(), top_tolerance=config.top_tolerance)
    if config.scheme == "gn":
        if config.gn_start == "initial":
            start = (0.0, 0.0)
            if es.epoch.fix is not None:
                from shadowmatch.core.geodesy import geodetic_to_enu

                e0, n0, _ = geodetic_to_enu(
                    es.epoch.fix.lat_deg, es.epoch.fix.lon_deg, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0
                )
                start = (float(e0), float(n0))
        else:
            start = (est.east_m, est.north_m)
        e, n, cov, _ = gauss_newton_refine(es, config, start)
        j = es.cands.nearest(e, n)
        est = Estimate(e, n, float(es.cands.h_m[j]), cov, 1, j, float(es.score[j]))
    return fix_from_estimate(es, est, config)


def match_epoch(epoch: Epoch, tiles: TileSource, config: MatchConfig | None = None) -> Fix:
    """Shadow-match one epoch against a tile source. Never raises for bad luck (see module doc)."""
    cfg = config or MatchConfig()
    if not isinstance(epoch, Epoch):
        raise InputError(f"match_epoch needs an Epoch, got {type(epoch).__name__}")
    return match_scored(score_epoch(epoch, tiles, cfg), cfg)


def match_epochs(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig | None = None) -> list[Fix]:
    """Match a sequence of epochs (time order); with ``config.filter`` ≠ 'none', filter over time."""
    cfg = config or MatchConfig()
    eps = list(epochs)
    for e in eps:
        if not isinstance(e, Epoch):
            raise InputError(f"match_epochs needs Epoch objects, got {type(e).__name__}")
    if cfg.filter == "none":
        return [match_epoch(e, tiles, cfg) for e in eps]
    from shadowmatch.core.filtering import run_filter

    return run_filter(eps, tiles, cfg)
