"""Fixes from estimates: a position with its uncertainty and quality, or a reason why there is none."""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.core.estimates import Estimate
from shadowmatch.core.fix import Fix, Quality
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.core.likelihood import EpochScores
from shadowmatch.core.observations import Epoch
from shadowmatch.core.options import MatchConfig
from shadowmatch.core.uncertainty import ellipse_from_cov, radius95_m

__all__ = ["failed_fix", "fix_from_estimate"]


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
    cov = np.asarray(est.cov_en_m2, dtype=np.float64) + np.eye(2) * config.sigma_floor_m**2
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
        scheme=config.scheme_label,
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
        street_azimuth_deg=es.street_azimuth_deg,
        search_radius_m=es.search_radius_m,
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
        scheme=config.scheme_label,
        filter=filter_name,
        init_lat_deg=fix.lat_deg if fix is not None else None,
        init_lon_deg=fix.lon_deg if fix is not None else None,
    )
