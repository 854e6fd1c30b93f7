"""What 3D-mapping-aided ranging and the motion model need from a RINEX file, per observation row:
corrected pseudoranges, satellite positions and velocities, Doppler range rates; and per epoch the
receiver's Doppler velocity.

- **Corrected pseudorange** ``ρ_c = P − c·TGD + c·dts − I − T − S`` [m]: the satellite clock (with
  relativity) and group delay, the Klobuchar ionosphere scaled to the carrier, the Saastamoinen
  troposphere and the Sagnac term, all evaluated at the epoch's SPP position (or the last good one). Over
  the few tens of metres a search covers these terms change by well under a millimetre, so ``ρ_c`` is the
  geometric range from any candidate to ``sat_ecef_m`` plus the receiver clock, multipath/NLOS delay and
  noise.
- **Range rate** ``ρ̇ = −λ·D + c·ḋts`` [m/s] from the Doppler ``D`` [Hz] (positive when approaching),
  with the satellite clock drift; the satellite velocity by central differences of the broadcast orbit
  (±0.5 s).
- **Receiver velocity**: weighted least squares on ``ρ̇_s − v_s·u_s = −u_s·v_r + ḃ`` (velocity east/north/up
  and one clock drift), weights from elevation and C/N0, with iterative exclusion of outliers (reflected
  signals have biased Doppler too) while the residuals fail a χ² test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import ecef_point_to_geodetic, enu_rotation
from shadowmatch.core.gnss.corrections import klobuchar_m, sagnac_m, tropo_saastamoinen_m
from shadowmatch.core.gnss.navdata import Nav
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import CLIGHT_MPS, MAX_SAT_SPEED_MPS, sat_pos_clk
from shadowmatch.core.gnss.spp import SatRows

__all__ = ["RowMeasurements", "doppler_velocity", "row_measurements"]

_DT_S = 0.5
"""Half-step of the central differences of orbits and clocks [s]."""
RATE_SIGMA_MPS = 0.3
"""Doppler range-rate noise at zenith for a strong signal [m/s] (u-blox class receivers)."""


@dataclass
class RowMeasurements:
    """Per observation row (the :class:`ObsTable` order): ``pr_corrected_m`` (n,), ``sat_ecef_m`` (n, 3),
    ``range_rate_mps`` (n,), ``sat_vel_ecef_mps`` (n, 3), ``el_deg`` (n,) at the receiver; NaN where
    unknown."""

    pr_corrected_m: F64
    sat_ecef_m: F64
    range_rate_mps: F64
    sat_vel_ecef_mps: F64
    el_deg: F64


def row_measurements(obs: ObsTable, nav: Nav, rows: SatRows, rx_ecef_m: F64) -> RowMeasurements:
    """Corrected pseudoranges, satellite velocities and range rates of every row (see the module
    docstring). ``rx_ecef_m`` (n_epochs, 3): the receiver position used for the corrections per epoch
    (NaN rows: no corrections for that epoch)."""
    n = obs.prn.size
    pr_c = np.full(n, np.nan)
    rate = np.full(n, np.nan)
    el = np.full(n, np.nan)
    valid = rows.valid.copy()
    # satellite velocity and clock drift by central differences at the transmission time
    t_tx = obs.t_gps_s[obs.epoch] - np.where(np.isfinite(obs.pr_m), obs.pr_m, 0.0) / CLIGHT_MPS - rows.dts_s
    sys = np.where(valid, obs.sys, "X")
    p_hi, c_hi, _, ok_hi = sat_pos_clk(nav, sys, obs.prn, t_tx + _DT_S)
    p_lo, c_lo, _, ok_lo = sat_pos_clk(nav, sys, obs.prn, t_tx - _DT_S)
    ok_v = valid & ok_hi & ok_lo
    vel = np.where(ok_v[:, None], (p_hi - p_lo) / (2 * _DT_S), np.nan)
    with np.errstate(invalid="ignore"):
        ok_v &= np.sqrt(np.einsum("ij,ij->i", vel, vel)) < MAX_SAT_SPEED_MPS  # a corrupt record
    vel[~ok_v] = np.nan
    ddts = np.where(ok_v, (c_hi - c_lo) / (2 * _DT_S), np.nan)
    f_scale = (1575.42e6 / rows.freq_hz) ** 2
    ion = nav.ion_gps
    for k, sl in enumerate(obs.epoch_slices()):
        x = rx_ecef_m[k]
        if not np.all(np.isfinite(x)):
            continue
        idx = np.arange(sl.start, sl.stop)[valid[sl]]
        if idx.size == 0:
            continue
        lat, lon, h = ecef_point_to_geodetic(float(x[0]), float(x[1]), float(x[2]))
        d = rows.sat_ecef_m[idx] - x
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        enu = (d / r[:, None]) @ enu_rotation(lat, lon).T
        e_deg = np.degrees(np.arcsin(np.clip(enu[:, 2], -1.0, 1.0)))
        a_deg = np.degrees(np.arctan2(enu[:, 0], enu[:, 1])) % 360.0
        iono = klobuchar_m(ion, float(obs.t_gps_s[k]), lat, lon, a_deg, e_deg) * f_scale[idx]
        trop = tropo_saastamoinen_m(lat, h, e_deg)
        sag = sagnac_m(rows.sat_ecef_m[idx], x)
        pr_c[idx] = rows.pr_m[idx] + CLIGHT_MPS * rows.dts_s[idx] - iono - trop - sag
        el[idx] = e_deg
    if obs.doppler_hz is not None:
        lam = CLIGHT_MPS / rows.freq_hz
        rate = -lam * obs.doppler_hz + CLIGHT_MPS * ddts
    bad = ~(np.isfinite(pr_c) & (pr_c > 1.0e7) & (pr_c < 1.0e8))
    pr_c[bad] = np.nan
    return RowMeasurements(pr_c, np.where(valid[:, None], rows.sat_ecef_m, np.nan), rate, vel, el)


def doppler_velocity(
    sat_ecef_m: F64,
    sat_vel_ecef_mps: F64,
    range_rate_mps: F64,
    el_deg: F64,
    cn0_dbhz: F64,
    rx_ecef_m: F64,
    *,
    p_fa: float = 1e-3,
    max_exclude_frac: float = 0.34,
) -> tuple[F64, float, NDArray[np.bool_]] | None:
    """Receiver velocity east/north/up [m/s] (3,), its horizontal 1-σ per axis [m/s] and the rows used (n,)
    from one epoch's rows (arrays (n,) / (n, 3)); None with fewer than 5 usable rows or a bad geometry."""
    from shadowmatch.core.gnss.spp import _chi2_thr

    ok = (np.isfinite(range_rate_mps) & np.all(np.isfinite(sat_vel_ecef_mps), axis=1)
          & np.all(np.isfinite(sat_ecef_m), axis=1) & np.isfinite(el_deg) & (el_deg > 5.0))
    if ok.sum() < 5:
        return None
    lat, lon, _ = ecef_point_to_geodetic(float(rx_ecef_m[0]), float(rx_ecef_m[1]), float(rx_ecef_m[2]))
    rot = enu_rotation(lat, lon)
    d = sat_ecef_m - rx_ecef_m
    u = d / np.linalg.norm(d, axis=1)[:, None]
    y = range_rate_mps - np.einsum("ij,ij->i", sat_vel_ecef_mps, u)
    h = np.concatenate([-(u @ rot.T), np.ones((len(u), 1))], axis=1)  # unknowns: v_e, v_n, v_u, drift
    sin_el = np.sin(np.radians(np.clip(el_deg, 1.0, 90.0)))
    cn0 = np.where(np.isfinite(cn0_dbhz), cn0_dbhz, 30.0)
    var = RATE_SIGMA_MPS**2 * (1.0 + 1.0 / sin_el**2) * 10.0 ** (np.maximum(0.0, 45.0 - cn0) / 10.0)
    w = 1.0 / var
    use = ok.copy()
    max_excl = int(max_exclude_frac * ok.sum())
    n_excl = 0
    while True:
        hu, wu = h[use], w[use]
        try:
            q = np.linalg.inv(hu.T @ (hu * wu[:, None]))
        except np.linalg.LinAlgError:
            return None
        x = q @ (hu.T @ (wu * y[use]))
        v = y - h @ x
        dof = int(use.sum()) - 4
        chi2 = float(np.sum(w[use] * v[use] ** 2))
        if dof < 2 or n_excl >= max_excl or chi2 <= _chi2_thr(dof, p_fa):
            break
        worst = int(np.flatnonzero(use)[np.argmax(np.abs(v[use]) * np.sqrt(w[use]))])
        use[worst] = False
        n_excl += 1
    s0 = max(1.0, chi2 / dof) if dof > 0 else 1.0
    sig_h = math.sqrt(max(1e-6, 0.5 * (q[0, 0] + q[1, 1]) * s0))
    return x[:3], sig_h, use
