"""The street frame: along and across a street axis, and where the axis comes from.

Conventional GNSS errs mostly across the street and shadow matching is strongest across it, so errors,
search areas, priors and simulated fix errors are all expressed in this frame. An axis azimuth θ
[deg, clockwise from true north] gives the along-street unit vector ``(sin θ, cos θ)`` (east, north)
and the across-street unit vector ``(cos θ, −sin θ)``, 90° clockwise from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.match.uncertainty import ellipse_from_cov

__all__ = ["StreetFrame", "street_axis_from_cov", "street_axis_from_skymask"]


@dataclass(frozen=True)
class StreetFrame:
    """A street axis ``azimuth_deg`` [deg, clockwise from true north; θ and θ + 180° are the same street]."""

    azimuth_deg: float

    @property
    def along(self) -> tuple[float, float]:
        """Along-street unit vector (east, north)."""
        th = math.radians(self.azimuth_deg)
        return math.sin(th), math.cos(th)

    @property
    def across(self) -> tuple[float, float]:
        """Across-street unit vector (east, north), 90° clockwise from :attr:`along`."""
        ue, un = self.along
        return un, -ue

    def to_along_across(self, east_m: ArrayLike, north_m: ArrayLike) -> tuple[F64, F64]:
        """(along, across) components [m] of (east, north) offsets [m] (shapes broadcast)."""
        e = np.asarray(east_m, dtype=np.float64)
        n = np.asarray(north_m, dtype=np.float64)
        ue, un = self.along
        return e * ue + n * un, e * un - n * ue

    def to_east_north(self, along_m: ArrayLike, across_m: ArrayLike) -> tuple[F64, F64]:
        """(east, north) [m] of (along, across) components [m] (the inverse of :meth:`to_along_across`)."""
        a = np.asarray(along_m, dtype=np.float64)
        c = np.asarray(across_m, dtype=np.float64)
        ue, un = self.along
        return a * ue + c * un, a * un - c * ue

    def covariance(self, along_sigma_m: float, across_sigma_m: float) -> F64:
        """The (2, 2) east/north covariance [m²] of independent along/across errors with these σ [m]."""
        ua = np.array(self.along)
        uc = np.array(self.across)
        return np.asarray(along_sigma_m**2 * np.outer(ua, ua) + across_sigma_m**2 * np.outer(uc, uc), dtype=np.float64)


def street_axis_from_skymask(el_deg: NDArray[np.floating], *, smooth_deg: float = 15.0) -> float:
    """The street's azimuth [deg, in [0, 180)] from one or more boundaries: the axis θ along which
    the sky is most open in both directions, minimising ``mean b(θ) + b(θ + 180°)`` after a
    ±``smooth_deg`` moving average.

    ``el_deg``: (n_az,) or (n_points, n_az) boundary elevations [deg]; several points are averaged.
    """
    b = np.asarray(el_deg, dtype=np.float64)
    if b.ndim == 2:
        b = b.mean(axis=0)
    n_az = len(b)
    if n_az < 4 or n_az % 2:
        raise InputError(f"a boundary needs an even number of azimuth bins ≥ 4, got {n_az}")
    w = max(0, round(smooth_deg * n_az / 360.0))
    if w:
        ext = np.concatenate([b[-w:], b, b[:w]])
        k = np.ones(2 * w + 1) / (2 * w + 1)
        b = np.convolve(ext, k, mode="valid")
    half = n_az // 2
    g = b[:half] + b[half:]
    k_best = int(np.argmin(g))
    return float(((k_best + 0.5) * 360.0 / n_az) % 180.0)


def street_axis_from_cov(cov_en_m2: F64) -> float:
    """The street's azimuth [deg, in [0, 180)] from an initial fix's covariance: conventional GNSS
    errs mostly across the street, so the street runs along the minor axis."""
    _, _, az_major = ellipse_from_cov(cov_en_m2)
    return float((az_major + 90.0) % 180.0)
