"""Fixes from estimates: a position with its uncertainty and quality (:mod:`~shadowmatch.core.match.integrity`),
the conventional fix where shadow matching has no evidence, or a reason why there is no fix."""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.estimates import Estimate
from shadowmatch.core.match.fix import Fix, Quality
from shadowmatch.core.match.integrity import (
    FAIR_RADIUS_M,
    GOOD_MIN_SATELLITES,
    GOOD_RADIUS_M,
    Check,
    consistency,
    widened,
)
from shadowmatch.core.match.likelihood import EpochScores
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.uncertainty import ellipse_from_cov, radius95_m
from shadowmatch.core.obs.observations import Epoch

__all__ = ["OUTSIDE_SHARE", "conventional_fix", "failed_fix", "fix_from_estimate", "initial_fix_check",
           "no_evidence_fix", "outside_coverage", "uncovered_share"]

OUTSIDE_SHARE = 0.9
"""The posterior share on uncovered cells above which an epoch is outside the archive's coverage: its fix is
the conventional one."""
PARTLY_OUTSIDE_SHARE = 0.5
"""The share above which a fix is ``poor`` for lying partly outside the archive's coverage (the posterior
mean and covariance still hold both parts)."""


def uncovered_share(es: EpochScores, log_post: F64) -> float:
    """The share of the posterior ``log_post`` (n,) (log masses over ``es.cands``) on uncovered cells."""
    unc = es.cands.uncovered_mask
    if not unc.any():
        return 0.0
    w = np.exp(log_post - np.max(log_post))
    return float(w[unc].sum() / w.sum())


def outside_coverage(es: EpochScores, log_post: F64) -> str | None:
    """Why the epoch is outside the archive's coverage (its conventional fix stands), or None: more than
    :data:`OUTSIDE_SHARE` of the posterior lies on uncovered cells."""
    share = uncovered_share(es, log_post)
    if share <= OUTSIDE_SHARE:
        return None
    return (f"outside the archive's coverage: {share:.0%} of the posterior lies where the archive has no tiles, "
            "the conventional fix stands")


def _quality(r95: float, n_sat: int, n_cand: int, consistent: bool) -> Quality:
    if n_cand < 2 or not consistent:
        return "poor"
    if r95 <= GOOD_RADIUS_M and n_sat >= GOOD_MIN_SATELLITES:
        return "good"
    if r95 <= FAIR_RADIUS_M:
        return "fair"
    return "poor"


def initial_fix_check(es: EpochScores, east_m: float, north_m: float, cov_en_m2: F64) -> Check | None:
    """The test of a position (offsets [m] from ``es``'s origin, covariance [m²]) against the epoch's
    conventional fix and its covariance (None without one)."""
    f = es.epoch.fix
    if f is None:
        return None
    fe, fn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0)
    return consistency("the conventional fix", (east_m, north_m), cov_en_m2, (float(fe), float(fn)),
                       f.cov_matrix_m2())


def fix_from_estimate(
    es: EpochScores, est: Estimate, config: MatchConfig, *, filter_name: str = "none",
    checks: list[Check] | None = None, outside_share: float = 0.0,
) -> Fix:
    """The :class:`Fix` of an estimate (offsets from ``es``'s origin) with its uncertainty, checked against the
    conventional fix and any other ``checks`` (:mod:`~shadowmatch.core.match.integrity`): a failed check makes the fix
    ``poor`` and widens its covariance to hold the other estimate. ``outside_share``: the posterior's share on
    uncovered cells; above :data:`PARTLY_OUTSIDE_SHARE` the fix is ``poor``."""
    lat, lon, _ = enu_to_geodetic(est.east_m, est.north_m, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0)
    cov = np.asarray(est.cov_en_m2, dtype=np.float64) + np.eye(2) * config.uncertainty.sigma_floor_m**2
    tests = list(checks or [])
    spp = initial_fix_check(es, est.east_m, est.north_m, cov)
    if spp is not None:
        tests.append(spp)
    failed = [c for c in tests if not c.passed]
    if failed:
        cov = widened(cov, failed)
    notes = [c.describe() for c in failed]
    if outside_share > PARTLY_OUTSIDE_SHARE:
        notes.append(f"partly outside the archive's coverage: {outside_share:.0%} of the posterior")
    s1, s2, az = ellipse_from_cov(cov)
    r95 = radius95_m(cov)
    fix = es.epoch.fix
    return Fix(
        utc=es.epoch.utc,
        gps_millis=es.epoch.gps_millis,
        ok=True,
        lat_deg=float(lat),
        lon_deg=float(lon),
        h_m=float(est.h_m + (config.calibration.height_offset_m or 0.0)),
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
        quality=_quality(r95, es.n_satellites, len(es.cands), not notes),
        reason="; ".join(notes) or None,
        scheme=config.scoring.scheme_label,
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
        street_azimuth_deg=es.street_azimuth_deg,
        search_radius_m=es.search_radius_m,
    )


def conventional_fix(epoch: Epoch, reason: str, config: MatchConfig, *, n_satellites: int = 0,
                     filter_name: str = "none") -> Fix:
    """The epoch's conventional fix with its covariance, ``quality='conventional'``, and why shadow matching
    gave none (outside the archive's coverage, no outdoor candidates); a failed fix when there is no
    conventional fix either."""
    f = epoch.fix
    if f is None:
        return failed_fix(epoch, reason, config, n_satellites=n_satellites, filter_name=filter_name)
    cov = f.cov_matrix_m2()
    s1, s2, az = ellipse_from_cov(cov)
    return Fix(
        utc=epoch.utc, gps_millis=epoch.gps_millis, ok=True, reason=reason, lat_deg=f.lat_deg, lon_deg=f.lon_deg,
        h_m=f.h_m, cov_en_m2=[[float(cov[0, 0]), float(cov[0, 1])], [float(cov[1, 0]), float(cov[1, 1])]],
        sigma_east_m=math.sqrt(max(cov[0, 0], 0.0)), sigma_north_m=math.sqrt(max(cov[1, 1], 0.0)),
        ellipse_semi_major_m=s1, ellipse_semi_minor_m=s2, ellipse_azimuth_deg=az, radius95_m=radius95_m(cov),
        n_satellites=n_satellites, quality="conventional", scheme=config.scoring.scheme_label, filter=filter_name,
        init_lat_deg=f.lat_deg, init_lon_deg=f.lon_deg,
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
        scheme=config.scoring.scheme_label,
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
    )


def no_evidence_fix(es: EpochScores, config: MatchConfig, filter_name: str = "none") -> Fix:
    """The fix of an epoch that scoring could not score: its conventional fix (``quality='conventional'``)
    where it has one and the trouble was the archive (no candidates near it) or the satellites, else a failed
    fix with the reason."""
    reason = es.reason or "no solution"
    if es.epoch.fix is not None:
        return conventional_fix(es.epoch, f"{reason}: the conventional fix", config, n_satellites=es.n_satellites,
                                filter_name=filter_name)
    return failed_fix(es.epoch, reason, config, n_satellites=es.n_satellites, filter_name=filter_name)
