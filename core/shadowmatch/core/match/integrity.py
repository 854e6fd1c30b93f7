"""Integrity of a fix: is it consistent with the other evidence, and what do its quality flag and radius promise.

A mobile backend acts on the fix and its radius; a wrong fix with a tight radius is worse than none. In the
spirit of RAIM (Brown 1992) and ARAIM (Blanch et al. 2015), a shadow-matching fix is checked against
independent-enough evidence, each test a Mahalanobis distance D² of the difference Δ of two estimates under
the sum of their covariances, against the χ² quantile with 2 degrees of freedom at :data:`CONSISTENCY_P`:

- **the conventional fix** (the initial fix and its covariance): the fix must lie where the conventional
  fix's covariance allows it, widened by the fix's own;
- **forwards against backwards** (the smoother): the forward filter's estimate and the backward filter's
  (each with the epoch's own likelihood) describe the same epoch from the past and from the future; a
  filter that has locked onto a wrong mode in one direction disagrees with the other.

A fix that fails a test is ``poor`` whatever its radius, and its covariance is widened by ΔΔᵀ so that its
95 % radius also holds the other estimate (a protection radius under the fault "the other one was right").
A fix that passes every test is ``good`` (95 % radius ≤ :data:`GOOD_RADIUS_M`, at least
:data:`GOOD_MIN_SATELLITES` satellites) or ``fair`` (95 % radius ≤ :data:`FAIR_RADIUS_M`); ``conventional``
marks the conventional fix reported where shadow matching has no evidence (outside the archive's coverage,
no outdoor candidates). docs/matching.md measures what each level delivers on every real recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64

__all__ = [
    "CONSISTENCY_D2",
    "CONSISTENCY_P",
    "FAIR_RADIUS_M",
    "GOOD_MIN_SATELLITES",
    "GOOD_RADIUS_M",
    "Check",
    "consistency",
    "widened",
]

CONSISTENCY_P = 0.999
"""Probability that a test passes when both estimates are right and their covariances honest."""
CONSISTENCY_D2 = -2.0 * math.log(1.0 - CONSISTENCY_P)
"""The χ²₂ quantile at :data:`CONSISTENCY_P` (13.8): the largest D² a consistent pair may have."""
GOOD_RADIUS_M = 5.0
"""Largest 95 % radius of a ``good`` fix [m]."""
GOOD_MIN_SATELLITES = 6
"""Fewest scored satellites of a ``good`` fix."""
FAIR_RADIUS_M = 15.0
"""Largest 95 % radius of a ``fair`` fix [m]."""


@dataclass(frozen=True)
class Check:
    """One consistency test: its name, D² and the difference Δ (east, north) [m] of the two estimates."""

    name: str
    d2: float
    delta_en_m: tuple[float, float]

    @property
    def passed(self) -> bool:
        return self.d2 <= CONSISTENCY_D2

    def describe(self) -> str:
        return f"inconsistent with {self.name}: {math.sqrt(self.d2):.1f}σ, {math.hypot(*self.delta_en_m):.0f} m apart"


def consistency(name: str, a_en_m: tuple[float, float], cov_a_m2: F64, b_en_m: tuple[float, float],
                cov_b_m2: F64) -> Check:
    """The test of estimate a against estimate b, (east, north) [m] with their 2×2 covariances [m²]."""
    d = np.array([a_en_m[0] - b_en_m[0], a_en_m[1] - b_en_m[1]], dtype=np.float64)
    s = np.asarray(cov_a_m2, dtype=np.float64) + np.asarray(cov_b_m2, dtype=np.float64)
    try:
        d2 = float(d @ np.linalg.solve(s, d))
    except np.linalg.LinAlgError:
        d2 = math.inf
    return Check(name, d2 if math.isfinite(d2) else math.inf, (float(d[0]), float(d[1])))


def widened(cov_m2: F64, checks: list[Check]) -> F64:
    """``cov_m2`` plus ΔΔᵀ of every failed check: the covariance of a fix that may be the wrong one of two."""
    out = np.array(cov_m2, dtype=np.float64)
    for c in checks:
        if not c.passed:
            d = np.asarray(c.delta_en_m)
            out += np.outer(d, d)
    return out
