"""Uncertainty of a horizontal position: weighted covariances, 1-σ error ellipses and 95 % radii."""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.core.arrays import F64

__all__ = ["ellipse_from_cov", "radius95_m", "weighted_cov"]


def weighted_cov(east_m: F64, north_m: F64, w: F64, mean_en: tuple[float, float], spacing_m: float) -> F64:
    """The (2, 2) covariance [m²] of points (east, north) [m] with normalised weights ``w`` (n,) about
    ``mean_en``, plus the quantisation variance ``spacing_m²/12`` of a grid of that spacing per axis."""
    de = east_m - mean_en[0]
    dn = north_m - mean_en[1]
    q = spacing_m**2 / 12.0
    cen = float(w @ (de * dn))
    return np.array([[float(w @ (de * de)) + q, cen], [cen, float(w @ (dn * dn)) + q]], dtype=np.float64)


def ellipse_from_cov(cov_en_m2: F64) -> tuple[float, float, float]:
    """1-σ ellipse of a 2×2 east/north covariance [m²]: (semi-major [m], semi-minor [m], azimuth of
    the major axis [deg, clockwise from north, in [0, 180)])."""
    c = np.asarray(cov_en_m2, dtype=np.float64)
    c = 0.5 * (c + c.T)
    w, v = np.linalg.eigh(c)
    w = np.maximum(w, 0.0)
    major = v[:, 1]
    az = math.degrees(math.atan2(major[0], major[1])) % 180.0
    return math.sqrt(w[1]), math.sqrt(w[0]), az


_PHI = (np.arange(32) + 0.5) * (math.pi / 32)  # symmetric: half a turn is enough
_COS2 = np.cos(_PHI) ** 2
_SIN2 = np.sin(_PHI) ** 2
_RGRID = np.linspace(0.0, 1.0, 129)


def radius95_m(cov_en_m2: F64, p: float = 0.95) -> float:
    """Radius [m] of the circle about the estimate holding probability ``p`` of a zero-mean 2-D
    Gaussian with this covariance: P(R) = mean over φ of 1 − exp(−R² / (2(σ1² cos²φ + σ2² sin²φ)))
    (32-point angular quadrature over half a turn), inverted by interpolation on a fine grid (relative error < 1e-3)."""
    s1, s2, _ = ellipse_from_cov(cov_en_m2)
    if s1 <= 0.0:
        return 0.0
    k = np.maximum(s1 * s1 * _COS2 + s2 * s2 * _SIN2, 1e-300)
    hi = s1 * math.sqrt(-2.0 * math.log(1.0 - p)) * 1.001
    r = _RGRID * hi
    prob = np.mean(1.0 - np.exp(-(r[:, None] ** 2) / (2.0 * k[None, :])), axis=1)
    return float(np.interp(p, prob, r))
