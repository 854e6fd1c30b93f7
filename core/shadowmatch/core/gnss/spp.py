"""Single point positioning (SPP) on code pseudoranges: the initial fix for shadow matching.

Algorithm (``docs/gnss.md``):

1. Satellite states for every observation row at once (vectorised): transmission time
   ``t_tx = t_rx − P/c − dts``, broadcast orbit and clock at ``t_tx``, group delay (TGD / BGD) applied.
2. Per epoch, iterated weighted least squares (Gauss–Newton) for position and one receiver clock per
   system (GPS with QZSS, GLONASS, Galileo, BeiDou: the inter-system terms), with Sagnac, Klobuchar
   ionosphere (scaled to each carrier) and Saastamoinen troposphere; elevation mask.
3. Weights: ``σ² = σ0²·(1 + 1/sin²el)·10^(max(0, C/N0_ref − C/N0)/10) + σ_eph² + (0.5·iono)² + tropo²``,
   so low and weak signals (the likely NLOS ones in a canyon) count less.
4. Consistency check (RAIM-style fault exclusion, the 2013 paper's initialisation step): while the
   weighted residual sum fails a χ² test at ``1 − p_fa`` and the redundancy is ≥ 2, drop the satellite with
   the largest normalised (w-test) residual — the NLOS-like outlier — and re-solve; at most
   ``max_exclude_frac`` of the satellites are dropped.
5. Integrity: a fix needs a well-conditioned normal matrix and a height a receiver can have; else there
   is no fix. A fix whose residuals still fail the χ² test after the exclusions, or that has no
   redundancy to test (as many satellites as unknowns), is kept, its covariance scaled by the misfit
   (step 6), and flagged (``SppSolution.consistent`` False).
6. Covariance, calibrated: ``(HᵀWH)⁻¹ · s²`` with ``s = cov_scale · max(cov_min_factor, χ²/dof) ·
   (1 + cov_per_exclusion · n_excluded)``, rotated to east/north. The formal ``(HᵀWH)⁻¹`` alone holds
   the truth in 54–64 % of urban epochs within its 95 % radius: what remains after the exclusions is
   multipath and NLOS bias that the noise model does not describe. Its size follows the misfit left
   (χ²/dof, here scaling σ, not σ²) and how many satellites had to be excluded (how contaminated the
   sky is). ``cov_scale`` and ``cov_per_exclusion`` were fitted so that the 95 % radius holds the truth
   in 95 % of the epochs of the TST static and Tokyo drive recordings; on the TST drive (held out) it
   holds 96.6 % (``benchmarks/spp.py``, ``docs/gnss.md``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import ecef_point_to_geodetic, enu_rotation
from shadowmatch.core.gnss.corrections import carrier_hz, klobuchar_m, tropo_saastamoinen_m
from shadowmatch.core.gnss.navdata import Nav
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import CLIGHT_MPS, OMGE_GPS, broadcast_clock_poly, sat_pos_clk, select_eph

__all__ = [
    "GAMMA_L1_L5",
    "N_BAND_GROUPS",
    "SatRows",
    "SppOptions",
    "SppSolution",
    "prepare_rows",
    "solve_epoch",
    "spp",
]


_GROUP = {"G": 0, "J": 0, "R": 1, "E": 2, "C": 3}
"""Receiver clock group per system (L1-band signals): QZSS shares GPS's clock (same time scale and signal)."""
N_BAND_GROUPS = 4
"""Clock groups per band: an L5-band signal (GPS/QZSS L5, Galileo E5a, BeiDou B2a) of a system in group g
has the clock group ``g + N_BAND_GROUPS`` (phones' inter-frequency bias is metres)."""
GAMMA_L1_L5 = (1575.42 / 1176.45) ** 2
"""(f_L1 / f_L5)²: the broadcast group delay (GPS TGD, Galileo BGD E1/E5a) scaled to the L5 band."""


@dataclass(frozen=True)
class SppOptions:
    """SPP settings. Angles [deg], C/N0 [dB-Hz], lengths [m]."""

    el_mask_deg: float = 15.0
    cn0_mask_dbhz: float = 0.0
    systems: str = "GRECJ"
    sigma0_m: float = 0.5
    """Code noise at zenith for a strong signal [m]."""
    cn0_ref_dbhz: float = 45.0
    """C/N0 at and above which no C/N0 down-weighting applies [dB-Hz]."""
    cn0_weighting: bool = True
    raim: bool = True
    p_fa: float = 1e-2
    """False-alarm probability of the χ² consistency test."""
    max_exclude_frac: float = 0.34
    """At most this fraction of the satellites is excluded as outliers."""
    max_iter: int = 10
    glonass_weight: float = 1.5
    """σ factor for GLONASS (RTKLIB's EFACT_GLO)."""
    cov_scale: float = 0.96
    """Covariance calibration: σ factor at χ²/dof = 1 and no exclusion (fitted, see the module docstring)."""
    cov_min_factor: float = 0.3
    """Covariance calibration: the smallest misfit factor (χ²/dof below it counts as this)."""
    cov_per_exclusion: float = 0.7
    """Covariance calibration: σ grows by this fraction per excluded satellite (fitted)."""
    calibrate_cov: bool = True
    """False: the formal covariance (HᵀWH)⁻¹ · max(1, χ²/dof) of earlier versions."""
    max_condition: float = 1.0e10
    """Normal matrices worse conditioned than this are degenerate geometry: no fix."""
    atmosphere: bool = True
    """False: the pseudoranges come corrected for the ionosphere and the troposphere already (e.g. Google's
    derived corrected pseudoranges): the models set the weights only."""


@dataclass
class SppSolution:
    """One epoch's fix. ``ecef_m`` (3,) [m]; ``cov_ecef_m2`` (3, 3) [m²]; ``cov_en_m2`` (2, 2) [m²];
    ``clock_m``: receiver clock per group [m] (8,): L1-band G, R, E, C, then the L5 band of the same
    (:data:`N_BAND_GROUPS`; NaN when the group is absent); ``used`` (n,)
    bool over the epoch's rows; ``excluded``: satellite ids dropped by the consistency check."""

    t_gps_s: float
    ok: bool
    ecef_m: F64
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    h_m: float = math.nan
    cov_ecef_m2: F64 = field(default_factory=lambda: np.full((3, 3), np.nan))
    cov_en_m2: F64 = field(default_factory=lambda: np.full((2, 2), np.nan))
    clock_m: F64 = field(default_factory=lambda: np.full(2 * N_BAND_GROUPS, np.nan))
    n_used: int = 0
    used: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    excluded: list[str] = field(default_factory=list)
    residuals_m: F64 = field(default_factory=lambda: np.zeros(0))
    chi2: float = math.nan
    dof: int = 0
    consistent: bool = False
    """The residuals pass the χ² consistency test (after the exclusions)."""
    sigma_scale: float = math.nan
    """The σ factor applied to the formal covariance (HᵀWH)⁻¹ (calibration and misfit)."""
    message: str = ""


@dataclass
class SatRows:
    """Per observation row: satellite state at transmission time, corrected pseudorange, weights inputs.

    All arrays (n,) or (n, 3), in the row order of the :class:`ObsTable`."""

    sat_ecef_m: F64
    dts_s: F64
    var_eph_m2: F64
    pr_m: F64
    """Pseudorange with satellite group delay removed [m]."""
    valid: NDArray[np.bool_]
    freq_hz: F64
    group: NDArray[np.int64]
    var_factor: F64 | None = None
    """A factor on each row's variance (Android's multipath flag), or None."""


def prepare_rows(obs: ObsTable, nav: Nav, systems: str = "GRECJ") -> SatRows:
    """Satellite positions and clocks at transmission time for every row (vectorised over all epochs)."""
    n = obs.prn.size
    t_rx = obs.t_gps_s[obs.epoch]
    pr = obs.pr_m
    t_tx = t_rx - np.where(np.isfinite(pr), pr, 0.0) / CLIGHT_MPS
    tgd = np.zeros(n)
    glo_k = np.full(n, np.nan)
    band5 = np.char.find(obs.code.astype(str), "5") == 1 if n else np.zeros(0, dtype=bool)
    eph_idx: dict[str, NDArray[np.int64]] = {}
    have = nav.systems()
    for s in np.unique(obs.sys):
        s = str(s)
        if s not in _GROUP or s not in systems or s not in have:
            continue
        rows = np.flatnonzero(obs.sys == s)
        idx = select_eph(nav, s, obs.prn[rows], t_rx[rows])
        eph_idx[s] = idx
        ok = idx >= 0
        t_tx[rows[ok]] -= broadcast_clock_poly(nav, s, idx[ok], t_tx[rows[ok]])
        if s == "R":
            glo_k[rows[ok]] = nav.glonass["freq_num"][idx[ok]]
        else:
            g = np.nan_to_num(nav.kepler[s]["tgd"][idx[ok]])
            if s == "C":  # TGD1 is B1I's; B2a's (CNAV) is not in D1/D2 records: its clock group takes it
                g = np.where(np.char.startswith(obs.code[rows[ok]].astype(str), "C2"), g, 0.0)
            else:
                g = np.where(band5[rows[ok]], GAMMA_L1_L5 * g, g)
            tgd[rows[ok]] = g
    sys = np.where(np.isin(obs.sys, list(eph_idx)), obs.sys, "X")
    pos, dts, var, valid = sat_pos_clk(nav, sys, obs.prn, t_tx, eph_idx)
    valid &= np.isfinite(pr) & (pr > 1.0e7) & (pr < 6.0e7)
    group = np.array([_GROUP.get(str(s), -1) for s in obs.sys], dtype=np.int64) if n else np.zeros(0, np.int64)
    group = np.where((group >= 0) & band5, group + N_BAND_GROUPS, group)
    freq = carrier_hz(obs.sys, obs.code, glo_k)
    if obs.freq_hz is not None:
        freq = np.where(np.isfinite(obs.freq_hz) & (obs.freq_hz > 1.0e9), obs.freq_hz, freq)
    return SatRows(
        sat_ecef_m=pos, dts_s=dts, var_eph_m2=var, pr_m=pr - CLIGHT_MPS * tgd, valid=valid,
        freq_hz=freq, group=group, var_factor=obs.var_factor,
    )


def _geodetic(x: F64) -> tuple[float, float, float]:
    """ECEF (3,) [m] → (lat [deg], lon [deg], h [m]) of one point (the core's geodesy)."""
    return ecef_point_to_geodetic(x[0], x[1], x[2])


_CHI2_CACHE: dict[tuple[int, float], float] = {}


def _chi2_thr(dof: int, p_fa: float) -> float:
    """χ² quantile at 1 − p_fa for ``dof`` degrees of freedom (Wilson–Hilferty; within 2 % for dof ≥ 2)."""
    key = (dof, p_fa)
    v = _CHI2_CACHE.get(key)
    if v is None:
        z = NormalDist().inv_cdf(1.0 - p_fa)
        c = 2.0 / (9.0 * dof)
        v = dof * (1.0 - c + z * math.sqrt(c)) ** 3
        _CHI2_CACHE[key] = v
    return v


def solve_epoch(
    t_gps_s: float,
    sat_ecef_m: F64,
    dts_s: F64,
    var_eph_m2: F64,
    pr_m: F64,
    freq_hz: F64,
    group: NDArray[np.int64],
    cn0_dbhz: F64,
    sat_ids: NDArray[np.str_],
    ion: F64 | None,
    x0_ecef_m: F64 | None = None,
    opts: SppOptions = SppOptions(),
    var_factor: F64 | None = None,
) -> SppSolution:
    """Weighted LSQ fix of one epoch from its valid rows (arrays (n,) / (n, 3), already filtered);
    ``var_factor`` (n,) multiplies each row's measurement variance (None: 1)."""
    n = pr_m.size
    x = np.zeros(3) if x0_ecef_m is None else np.array(x0_ecef_m, dtype=np.float64)
    groups_present = np.unique(group)
    gcol = np.searchsorted(groups_present, group)
    ng = groups_present.size
    nx = 3 + ng
    active = np.ones(n, dtype=bool)
    excluded: list[str] = []
    sol = SppSolution(t_gps_s=t_gps_s, ok=False, ecef_m=np.full(3, np.nan), used=np.zeros(n, dtype=bool))
    if n < nx:
        sol.message = f"{n} satellites for {nx} unknowns"
        return sol
    clk = np.zeros(ng)
    sin_el = np.ones(n)
    el_deg = np.full(n, 90.0)
    iono_l1 = np.zeros(n)
    trop = np.zeros(n)
    f_scale = (1575.42e6 / freq_hz) ** 2
    cn0 = np.where(np.isfinite(cn0_dbhz), cn0_dbhz, opts.cn0_ref_dbhz - 10.0)
    cn0_fac = 10.0 ** (np.maximum(0.0, opts.cn0_ref_dbhz - cn0) / 10.0) if opts.cn0_weighting else np.ones(n)
    glo_fac = np.where(group == 1, opts.glonass_weight**2, 1.0)
    if var_factor is not None:
        glo_fac = glo_fac * np.where(np.isfinite(var_factor) & (var_factor > 0), var_factor, 1.0)
    max_excl = int(opts.max_exclude_frac * n)
    onehot = np.zeros((n, ng))
    onehot[np.arange(n), gcol] = 1.0
    have_pos = bool(np.linalg.norm(x) > 6.0e6)
    cov = np.full((nx, nx), np.nan)
    v = np.zeros(n)
    w = np.full(n, 0.01)
    el_ok = np.ones(n, dtype=bool)
    x_corr: F64 | None = None
    lat = lon = h = 0.0
    while True:
        converged = False
        for _it in range(opts.max_iter):
            d = sat_ecef_m - x
            r = np.sqrt(np.einsum("ij,ij->i", d, d))
            u = d / r[:, None]
            if have_pos and (x_corr is None or float(np.sum((x - x_corr) ** 2)) > 1.0e4):
                # geometry-dependent terms: recomputed only after the position moved > 100 m
                x_corr = x.copy()
                lat, lon, h = _geodetic(x)
                rot = enu_rotation(lat, lon)
                enu = u @ rot.T
                sin_el = np.clip(enu[:, 2], 1e-3, 1.0)
                el_deg = np.degrees(np.arcsin(sin_el))
                az_deg = np.degrees(np.arctan2(enu[:, 0], enu[:, 1])) % 360.0
                iono_l1 = klobuchar_m(ion, t_gps_s, lat, lon, az_deg, el_deg)
                trop = tropo_saastamoinen_m(lat, h, el_deg)
                var = (opts.sigma0_m**2 * (1.0 + 1.0 / sin_el**2) * cn0_fac * glo_fac + var_eph_m2
                       + (0.5 * iono_l1 * f_scale) ** 2 + (0.3 / (sin_el + 0.1)) ** 2)
                w = 1.0 / var
                el_ok = el_deg >= opts.el_mask_deg
            use = active & el_ok
            if opts.cn0_mask_dbhz > 0:
                use &= ~(cn0 < opts.cn0_mask_dbhz)
            sag = OMGE_GPS * (sat_ecef_m[:, 0] * x[1] - sat_ecef_m[:, 1] * x[0]) / CLIGHT_MPS
            iono = iono_l1 * f_scale if opts.atmosphere else 0.0
            model = r + sag + clk[gcol] - CLIGHT_MPS * dts_s + iono + (trop if opts.atmosphere else 0.0)
            v = pr_m - model
            gu = np.unique(gcol[use])
            if use.sum() < 3 + gu.size:
                sol.message = f"{int(use.sum())} usable satellites for {3 + gu.size} unknowns"
                return sol
            hm = np.concatenate([-u[use], onehot[use][:, gu]], axis=1)
            wu = w[use]
            hw = hm * wu[:, None]
            nmat = hm.T @ hw
            try:
                q = np.linalg.inv(nmat)
            except np.linalg.LinAlgError:
                sol.message = "singular geometry"
                return sol
            dx = q @ (hw.T @ v[use])
            x = x + dx[:3]
            clk[gu] += dx[3:]
            cov = q
            if not have_pos and np.linalg.norm(x) > 6.0e6:
                have_pos = True
                continue
            step = float(np.linalg.norm(dx[:3]))
            # After an exclusion the linearisation point is already within metres: one update is exact to
            # well under a millimetre (range curvature ~ step² / 20 000 km), so stop there.
            if have_pos and (step < 1e-3 or (excluded and step < 30.0)):
                converged = True
                break
        if not converged:
            sol.message = "least squares did not converge"
            return sol
        # residuals at the solution
        d = sat_ecef_m - x
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        sag = OMGE_GPS * (sat_ecef_m[:, 0] * x[1] - sat_ecef_m[:, 1] * x[0]) / CLIGHT_MPS
        atm = iono_l1 * f_scale + trop if opts.atmosphere else 0.0
        v = pr_m - (r + sag + clk[gcol] - CLIGHT_MPS * dts_s + atm)
        nu = int(use.sum())
        dof = nu - hm.shape[1]
        chi2 = float(np.sum(w[use] * v[use] ** 2))
        if not opts.raim or dof < 2 or len(excluded) >= max_excl or chi2 <= _chi2_thr(dof, opts.p_fa):
            break
        # w-test: normalised residuals with the residual covariance diag(σ²) − H Q Hᵀ
        qv = 1.0 / w[use] - np.einsum("ij,jk,ik->i", hm, cov, hm)
        wt = np.abs(v[use]) / np.sqrt(np.maximum(qv, 1e-6))
        worst = int(np.flatnonzero(use)[int(np.argmax(wt))])
        active[worst] = False
        excluded.append(str(sat_ids[worst]))
    sol.chi2, sol.dof, sol.n_used, sol.excluded = chi2, dof, nu, excluded
    cond = float(np.linalg.cond(nmat))
    if not math.isfinite(cond) or cond > opts.max_condition:
        sol.message = f"degenerate geometry (condition number {cond:.3g})"
        return sol
    lat, lon, h = _geodetic(x)
    if not -1000.0 <= h <= 20000.0:
        sol.message = f"implausible height {h:.0f} m (inconsistent measurements)"
        return sol
    # without redundancy nothing checks the fix: kept (it seeds matching), flagged, its σ as at χ²/dof = 1
    s0 = chi2 / dof if dof > 0 else 1.0
    sol.consistent = bool(dof > 0 and chi2 <= _chi2_thr(dof, opts.p_fa))
    if opts.calibrate_cov:
        scale = opts.cov_scale * max(opts.cov_min_factor, s0) * (1.0 + opts.cov_per_exclusion * len(excluded))
    else:
        scale = math.sqrt(max(1.0, s0))
    sol.sigma_scale = scale
    c3 = cov[:3, :3] * scale**2
    rot = enu_rotation(lat, lon)
    cen = rot @ c3 @ rot.T
    clock = np.full(2 * N_BAND_GROUPS, np.nan)
    gu_final = np.unique(gcol[use])
    clock[groups_present[gu_final]] = clk[gu_final]
    sol.ok = True
    sol.ecef_m = x
    sol.lat_deg, sol.lon_deg, sol.h_m = lat, lon, h
    sol.cov_ecef_m2 = c3
    sol.cov_en_m2 = cen[:2, :2]
    sol.clock_m = clock
    sol.used = use
    sol.residuals_m = v
    return sol


def spp(obs: ObsTable, nav: Nav, opts: SppOptions = SppOptions(), rows: SatRows | None = None) -> list[SppSolution]:
    """SPP for every epoch of an observation table. Each epoch starts from the previous fix (else the
    header's approximate position, else the Earth's centre)."""
    sr = rows if rows is not None else prepare_rows(obs, nav, opts.systems)
    ids = np.char.add(obs.sys.astype(str), np.char.zfill(obs.prn.astype(str), 2))
    if ids.size:  # a second signal of a satellite (L5 band) is named with its code: 'G05/5Q'
        band5 = np.char.find(obs.code.astype(str), "5") == 1
        ids = np.where(band5, np.char.add(np.char.add(ids, "/"), np.char.lstrip(obs.code.astype(str), "C")), ids)
    vf = sr.var_factor
    ion = nav.ion_gps
    x0 = obs.approx_ecef_m
    out: list[SppSolution] = []
    sysok = np.isin(obs.sys, list(opts.systems))
    for k, sl in enumerate(obs.epoch_slices()):
        m = sr.valid[sl] & sysok[sl]
        idx = np.flatnonzero(m) + sl.start
        t = float(obs.t_gps_s[k])
        if idx.size < 4:
            out.append(SppSolution(t_gps_s=t, ok=False, ecef_m=np.full(3, np.nan), message="fewer than 4 satellites"))
            continue
        vfi = vf[idx] if vf is not None else None
        sol = solve_epoch(t, sr.sat_ecef_m[idx], sr.dts_s[idx], sr.var_eph_m2[idx], sr.pr_m[idx], sr.freq_hz[idx],
                          sr.group[idx], obs.cn0_dbhz[idx], ids[idx], ion, x0, opts, vfi)
        if not sol.ok and x0 is not None:
            sol = solve_epoch(t, sr.sat_ecef_m[idx], sr.dts_s[idx], sr.var_eph_m2[idx], sr.pr_m[idx],
                              sr.freq_hz[idx], sr.group[idx], obs.cn0_dbhz[idx], ids[idx], ion, None, opts, vfi)
        if sol.ok:
            full = np.zeros(sl.stop - sl.start, dtype=bool)
            full[idx - sl.start] = sol.used
            sol.used = full
            if np.linalg.norm(sol.ecef_m) > 6.0e6:
                x0 = sol.ecef_m
        out.append(sol)
    return out
