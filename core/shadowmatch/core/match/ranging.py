"""3D-mapping-aided ranging: how consistent each candidate position is with the measured pseudoranges,
given which satellites its skymask predicts in line of sight (Groves & Adjrad 2019; Ng, Zhang & Hsu 2020).

For candidate c and satellite s with a corrected pseudorange ``ρ_s`` (``SatelliteObs.pr_corrected_m``:
geometric range + receiver clock + NLOS delay + noise) the residual is ``v_cs = ρ_s − |x_s − x_c|``. Over a
search area of tens of metres the range is linear in the offset to within 0.1 mm, so with the origin's
unit vectors ``u_s`` (east, north, up) ``v_cs = v_0s + u_s · Δx_c`` — one matrix product over candidates ×
satellites.

- **Receiver clock**, per candidate and clock group (GPS with QZSS, GLONASS, Galileo, BeiDou): the median
  residual of the satellites the candidate predicts in line of sight (robust to the NLOS ones the model
  misses); a group with no predicted-LOS satellite takes its smallest residual (NLOS delays are positive).
  The clock is a fitted parameter: the Gaussian LOS part is integrated over it (a flat prior), which adds
  ``½ log 2π − ½ log Σ 1/σ²`` per group and keeps candidates with few LOS satellites from being favoured.
- **LOS residual** ``d = v − b ~ N(0, σ²)`` with the SPP-style weight model
  ``σ² = σ0² (1 + 1/sin² el) 10^(max(0, C/N0_ref − C/N0)/10)``.
- **NLOS residual**: a positive delay, exponential with scale λ (``nlos_delay_m``), plus the same noise: the
  exponentially modified Gaussian ``p(d) = (1/λ) exp(σ²/2λ² − d/λ) Φ(d/σ − σ/λ)``.
- Each satellite's term mixes both by the predicted state and the C/N0 evidence, exactly as the
  probabilistic shadow-matching scheme mixes its probabilities:
  ``ℓ_cs = log[P_BB P_C/N0 N(d) + (1 − P_BB)(1 − P_C/N0) EMG(d)]``.

Everything is numpy over (n_cand, n_sat) arrays; :func:`log_ndtr` is a numpy implementation of log Φ
(the core does not depend on scipy).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64, Bool
from shadowmatch.core.geodesy import enu_rotation, geodetic_to_ecef

__all__ = [
    "CLOCK_GROUP",
    "RangingData",
    "clock_offsets",
    "log_emg",
    "log_gauss",
    "log_ndtr",
    "pr_sigma_m",
    "ranging_residuals",
    "up_components",
]

CLOCK_GROUP = {"G": 0, "J": 0, "R": 1, "E": 2, "C": 3, "S": 0, "I": 4}
"""Receiver clock group of each constellation (QZSS and SBAS share GPS time and signals)."""

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)

Floats = NDArray[np.floating[Any]]
"""float32 or float64 arrays: the densities compute in their input's precision."""


_ERFCC = (-1.26551223, 1.00002368, 0.37409196, 0.09678418, -0.18628806, 0.27886807, -1.13520398, 1.48851587,
          -0.82215223, 0.17087277)
"""Coefficients of Numerical Recipes' erfcc (Chebyshev fit; fractional error < 1.2e-7 everywhere)."""


def log_ndtr(x: Floats) -> Floats:
    """log Φ(x), the log of the standard normal CDF, elementwise (absolute error < 2e-7): for x ≤ 0
    ``log(erfc(|x|/√2)/2)`` with erfc by Numerical Recipes' erfcc evaluated in log form (no underflow in
    the left tail); for x > 0 ``log1p(−Φ(−x))``; for x > 5 (Φ(−x) < 3e-7) 0 without computing."""
    x = np.asarray(x)
    if x.dtype != np.float32:
        x = x.astype(np.float64, copy=False)
    out = np.zeros(x.shape, dtype=x.dtype)
    need = x <= 5.0
    xs = x[need]
    az = np.abs(xs)
    az *= 1.0 / math.sqrt(2.0)
    t = 0.5 * az
    t += 1.0
    np.reciprocal(t, out=t)
    p = np.full_like(t, _ERFCC[9])  # float32 in, float32 arithmetic: ~1e-6 relative, plenty for likelihoods
    for c in _ERFCC[8::-1]:
        p *= t
        p += c
    p -= az * az
    val = np.log(t)
    val += p
    val -= np.asarray(math.log(2.0), dtype=val.dtype)  # log Φ(−|x|)
    pos = xs > 0.0
    if pos.any():
        val[pos] = np.log1p(-np.exp(val[pos]))
    out[need] = val
    return out


def log_gauss(d: Floats, sigma: Floats) -> Floats:
    """log N(d; 0, σ²) elementwise [d, σ in m] (in ``d``'s float precision)."""
    z = d / sigma
    z *= z
    z *= -0.5
    z -= np.log(sigma) + _LOG_SQRT_2PI
    return z


def log_emg(d: Floats, sigma: Floats, scale_m: float | Floats) -> Floats:
    """log of the exponentially modified Gaussian: a positive delay, exponential with mean ``scale_m``
    [m], plus N(0, σ²) noise, at residual ``d`` [m] (elementwise, in ``d``'s float precision)."""
    lam = np.asarray(scale_m, dtype=d.dtype)
    x = d / sigma
    x -= sigma / lam
    out = log_ndtr(x)
    out -= d / lam
    out += sigma**2 / (2.0 * lam**2) - np.log(lam)
    return out


def pr_sigma_m(el_deg: F64, cn0_dbhz: F64, sigma0_m: float, cn0_ref_dbhz: float) -> F64:
    """1-σ of a line-of-sight pseudorange [m] (n,): ``σ0 √(1 + 1/sin² el) · 10^(max(0, ref − C/N0)/20)``
    (a missing C/N0 counts as 10 dB below the reference)."""
    sin_el = np.sin(np.radians(np.clip(np.asarray(el_deg, dtype=np.float64), 1.0, 90.0)))
    c = np.where(np.isfinite(cn0_dbhz), cn0_dbhz, cn0_ref_dbhz - 10.0)
    return np.asarray(sigma0_m * np.sqrt((1.0 + 1.0 / sin_el**2) * 10.0 ** (np.maximum(0.0, cn0_ref_dbhz - c) / 10.0)),
                      dtype=np.float64)


@dataclass(frozen=True)
class RangingData:
    """The satellites of an epoch that carry a corrected pseudorange, as arrays: ``index`` (m,) into the
    epoch's scored satellites, ``sat_ecef_m`` (m, 3), ``pr_m`` (m,) corrected pseudoranges, ``group`` (m,)
    clock groups (:data:`CLOCK_GROUP`), ``sigma_m`` (m,) LOS 1-σ."""

    index: I64
    sat_ecef_m: F64
    pr_m: F64
    group: I64
    sigma_m: F64

    def __len__(self) -> int:
        return len(self.index)


def ranging_residuals(
    data: RangingData,
    lat0_deg: float,
    lon0_deg: float,
    h0_m: float,
    east_m: F64,
    north_m: F64,
    up_m: F64,
) -> F64:
    """Residuals ``v = ρ − range`` [m] (n_cand, m) at candidates offset (east, north, up) [m] (n,) from the
    origin (lat0, lon0, h0 ellipsoidal), linearised about the origin (error < 0.1 mm within 100 m)."""
    x0 = np.asarray(geodetic_to_ecef(lat0_deg, lon0_deg, h0_m), dtype=np.float64).reshape(3)
    d = data.sat_ecef_m - x0
    r0 = np.sqrt(np.einsum("ij,ij->i", d, d))
    u = (d / r0[:, None]) @ enu_rotation(lat0_deg, lon0_deg).T  # (m, 3) east/north/up
    v0 = data.pr_m - r0
    enu = np.stack([np.asarray(east_m, dtype=np.float64), np.asarray(north_m, dtype=np.float64),
                    np.asarray(up_m, dtype=np.float64)], axis=1)
    return np.asarray(v0[None, :] + enu @ u.T, dtype=np.float64)


def up_components(data: RangingData, lat0_deg: float, lon0_deg: float, h0_m: float) -> F64:
    """The up component of each satellite's unit line-of-sight vector from (lat0, lon0, h0) (m,): how much
    its residual grows per metre the receiver is raised (sin of the elevation, seen from there)."""
    x0 = np.asarray(geodetic_to_ecef(lat0_deg, lon0_deg, h0_m), dtype=np.float64).reshape(3)
    d = data.sat_ecef_m - x0
    u = d / np.sqrt(np.einsum("ij,ij->i", d, d))[:, None]
    return np.asarray(u @ enu_rotation(lat0_deg, lon0_deg)[2], dtype=np.float64)


def clock_offsets(v: F64, los: Bool, group: I64, sigma_m: F64) -> tuple[F64, F64]:
    """Per candidate and clock group, the receiver clock [m]: the median residual of the predicted-LOS
    satellites of that group, else the group's smallest residual. Returns the clock of each satellite's
    group at each candidate (n, m) and the log of the clock integration factor per candidate (n,):
    ``Σ_groups with LOS (½ log 2π − ½ log Σ_LOS 1/σ²)``."""
    n, m = v.shape
    b = np.empty((n, m), dtype=np.float64)
    log_fac = np.zeros(n, dtype=np.float64)
    inv_var = 1.0 / sigma_m**2
    for g in np.unique(group):
        cols = np.flatnonzero(group == g)
        vg = v[:, cols]
        lg = los[:, cols]
        k = lg.sum(axis=1)
        srt = np.sort(np.where(lg, vg, np.inf), axis=1)
        lo = np.maximum((k - 1) // 2, 0)
        hi = np.maximum(k // 2, 0)
        rows = np.arange(n)
        med = 0.5 * (srt[rows, np.minimum(lo, len(cols) - 1)] + srt[rows, np.minimum(hi, len(cols) - 1)])
        clk = np.where(k > 0, med, vg.min(axis=1))
        b[:, cols] = clk[:, None]
        w = lg @ inv_var[cols]
        log_fac += np.where(k > 0, _LOG_SQRT_2PI - 0.5 * np.log(np.maximum(w, 1e-300)), 0.0)
    return b, log_fac
