"""The Gauss–Newton variant of probabilistic shadow matching (Ng, Zhang, Wen & Hsu, ION GNSS+ 2021).

The boundary test is made smooth so that the objective ``Σ_s −log P_LOS,s(x)`` has a gradient in the
horizontal position x; starting from the initial fix (or the best candidate), Levenberg-damped
Gauss–Newton steps refine the position. Ng et al. report that it suffers from local minima; we measure it
beside the candidate schemes.
"""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.match.likelihood import EpochScores
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.scoring import default_cn0_model
from shadowmatch.core.match.visibility import azimuth_bins

__all__ = ["gauss_newton_refine"]


def gauss_newton_refine(es: EpochScores, config: MatchConfig, start_en: tuple[float, float]) -> tuple[float, float, F64, int]:
    """Minimise Σ_s −log P_LOS,s(x) over the horizontal position x by Gauss–Newton.

    The boundary test is smooth: ``P_BB(x) = tanh(α(EL − atan(h / |d + Δd(x)|)))·τ + ½``, τ = (P_max −
    P_min)/2, with ``h`` and ``d`` the height and horizontal distance of the blocking edge at the
    satellite's azimuth, seen from the grid point nearest to x, and ``Δd(x) = −(x − p)·u`` the change of
    that distance when moving from the grid point p to x (``u``: unit vector towards the satellite's
    azimuth). Open-sky azimuths give P_BB = P_max. Returns (east, north, covariance (2, 2), iterations).
    """
    cands = es.cands.covered_only()  # the boundary model lives on covered cells only
    a = es.sat
    use = a["use"]
    az = a["az_deg"][use]
    el = a["el_deg"][use]
    cn0 = a["cn0_dbhz"][use]
    tr = a["tracked"][use]
    model = config.scoring.cn0_model or default_cn0_model()
    p = np.where(tr & np.isfinite(cn0), model.p_los(np.nan_to_num(cn0, nan=0.0)), config.scoring.p_untracked or 0.5)
    tau = 0.5 * (config.scoring.p_max - config.scoring.p_min)
    mid = 0.5 * (config.scoring.p_max + config.scoring.p_min)
    alpha = config.scoring.gn_alpha_per_deg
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
        pbb = np.where(open_sky, config.scoring.p_max, mid + tau * th)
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
    for it in range(1, config.scoring.gn_max_iter + 1):  # noqa: B007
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
