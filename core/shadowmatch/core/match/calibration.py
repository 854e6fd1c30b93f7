"""Self-calibration to the receiver: learn P(LOS | C/N0, elevation, constellation), P(LOS | not tracked),
the LOS pseudorange σ and the mean NLOS delay from the data being matched, with no truth.

The shipped C/N0 model comes from another receiver in another city, and a fixed split does not fit a
u-blox in Hong Kong. The unknown here is where the receiver was; the 3D model says, for every candidate,
which satellites it could see. Expectation–maximisation over that latent position:

- **E step**: for a sample of the epochs, the single-epoch posterior over candidates about the
  conventional fix, ``w_c ∝ exp(ℓ_c)`` with the current parameters; per satellite the expected
  line-of-sight state: for satellites with a corrected pseudorange, the posterior probability that it is
  LOS given its residual, prediction and C/N0 (the responsibility of the mixture's LOS part, averaged
  over candidates); for the others, the posterior share of candidates that predict it visible, mapped
  through the model-error probabilities ``P_max``/``P_min``.
- **M step**: a logistic regression of those soft labels on C/N0, elevation and constellation (Newton,
  lightly regularised); ``p_untracked`` = the mean soft label of untracked satellites; the σ scale = the
  responsibility-weighted RMS of normalised LOS residuals over the posterior, corrected for the degree of
  freedom each fitted clock takes from them; the NLOS delay = the weighted mean positive residual of the NLOS
  part; and, when the height datum is to be estimated (``estimate_height``), the offset from the model's
  heights to ellipsoidal ones: first the median of the conventional fixes' heights against their candidates'
  (a model's ground need not be its datum's zero: flat terrain at 0 m, heights above ground), then the weighted
  least-squares shift δh of every candidate's height that best explains the LOS residuals, each satellite's
  residual changing by (sin el − its clock group's weighted mean sin el)·δh once the clock is refitted. That
  shift also takes up what else has that elevation pattern (an ionosphere model's error at night): the offset is
  the one the ranging likelihood fits best, not necessarily the geometric one.

Three iterations on 150 epochs spread over the batch suffice, 1–2 s (each is one single-epoch scoring
per sampled epoch, on every second grid cell each way: the posterior's spread, not its detail, is what
the E step needs). The result
is a :class:`Calibration`: a set of :class:`~shadowmatch.core.match.options.MatchConfig` fields with its
provenance, saved as JSON (``shadowmatch fit-cn0 --archive …``) and reusable by the client and the server.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import MatchError
from shadowmatch.core.match.candidates import SearchArea, gather_candidates
from shadowmatch.core.match.likelihood import ranging_data, score_epoch
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.ranging import clock_offsets, log_emg, log_gauss, ranging_residuals, up_components
from shadowmatch.core.match.scoring import CN0Model, default_cn0_model, los_probability
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import TileSource

__all__ = ["CALIBRATED_FIELDS", "Calibration", "calibrate"]

CALIBRATED_FIELDS = ("cn0_model", "p_untracked", "pr_sigma0_m", "pr_sigma_factors", "nlos_delay_m")
"""The :class:`MatchConfig` fields a calibration sets (and ``height_offset_m`` when it estimated one)."""
MAX_HEIGHT_STEP_M = 20.0
"""Largest change of the height offset per EM iteration [m]."""
MIN_HEIGHT_EPOCHS = 10
"""Fewest sampled epochs with candidates (and, for its start, conventional heights) to estimate the height."""

_CN0_CENTRE_DBHZ = 35.0
_EL_CENTRE_DEG = 40.0


class Calibration(BaseModel):
    """A receiver's calibrated matching parameters (:data:`CALIBRATED_FIELDS`) and how they were found."""

    model_config = ConfigDict(extra="forbid")

    cn0_model: CN0Model
    p_untracked: float = Field(gt=0.0, lt=1.0)
    pr_sigma0_m: float = Field(gt=0.0, le=100.0)
    pr_sigma_factors: dict[str, float] = Field(default_factory=dict)
    nlos_delay_m: float = Field(gt=0.0, le=1000.0)
    height_offset_m: float | None = Field(default=None, ge=-200.0, le=200.0, description=(
        "the estimated offset from the archive's heights to ellipsoidal ones [m] (None: not estimated); it "
        "belongs to the archive as much as to the receiver"))
    provenance: dict[str, Any] = Field(default_factory=dict)

    def apply(self, config: MatchConfig) -> MatchConfig:
        """``config`` with the calibrated fields set; the height offset only where ``config`` leaves it
        automatic (None)."""
        update = {k: getattr(self, k) for k in CALIBRATED_FIELDS}
        if self.height_offset_m is not None and config.calibration.height_offset_m is None:
            update["height_offset_m"] = self.height_offset_m
        return config.updated(**update)


def _fit_logistic(x: F64, y: F64, ridge: float = 1.0, iters: int = 25) -> F64:
    """Coefficients β of P(y=1 | x) = 1/(1 + exp(−xβ)) for soft labels y ∈ [0, 1] (Newton–Raphson with a
    ridge on all but the intercept)."""
    beta = np.zeros(x.shape[1])
    reg = np.full(x.shape[1], ridge)
    reg[0] = 1e-6
    for _ in range(iters):
        z = x @ beta
        p = 1.0 / (1.0 + np.exp(-np.clip(z, -30, 30)))
        g = x.T @ (p - y) + reg * beta
        h = (x * (p * (1.0 - p))[:, None]).T @ x + np.diag(reg)
        try:
            step = np.linalg.solve(h, g)
        except np.linalg.LinAlgError:
            break
        beta -= step
        if float(np.max(np.abs(step))) < 1e-6:
            break
    return beta


def _sample(epochs: Sequence[Epoch], n: int) -> list[Epoch]:
    with_fix = [e for e in epochs if e.fix is not None]
    if len(with_fix) <= n:
        return with_fix
    idx = np.linspace(0, len(with_fix) - 1, n).round().astype(int)
    return [with_fix[i] for i in idx]


def _conventional_height_offset(sample: Sequence[Epoch], tiles: TileSource, cfg: MatchConfig) -> float | None:
    """The median over ``sample`` of the conventional fix's ellipsoidal height less the median model height of
    the candidates about it (None with fewer than :data:`MIN_HEIGHT_EPOCHS` such epochs): where a self-calibrated
    height offset starts, whatever the datum's prior."""
    d: list[float] = []
    for ep in sample:
        f = ep.fix
        if f is None or f.h_m is None:
            continue
        c = gather_candidates(tiles, f.lat_deg, f.lon_deg, SearchArea.circle(cfg.search.radius_m),
                              diffraction_el_deg=cfg.scoring.diffraction_el_deg, diffraction_az_deg=cfg.scoring.diffraction_az_deg,
                              max_tiles=cfg.search.max_tiles, antenna_height_m=cfg.antenna_height_m())
        if len(c):
            d.append(float(f.h_m) - float(np.median(c.h_m)))
    return float(np.clip(np.median(d), -200.0, 200.0)) if len(d) >= MIN_HEIGHT_EPOCHS else None


def calibrate(
    epochs: Sequence[Epoch],
    tiles: TileSource,
    config: MatchConfig | None = None,
    *,
    max_epochs: int = 150,
    iterations: int = 3,
    min_samples: int = 60,
    estimate_height: bool = False,
) -> Calibration:
    """Self-calibrate on ``epochs`` (see the module docstring), from ``config.calibration.height_offset_m`` (0 if None)
    and, with ``estimate_height``, estimating it too. Raises :class:`MatchError` when the epochs hold too few
    usable satellites near the archive (``min_samples`` tracked satellite-epochs)."""
    cfg = (config or MatchConfig()).updated(**{"filter": "none", "prior": "none"})
    if cfg.calibration.height_offset_m is None:
        cfg = cfg.updated(**{"height_offset_m": 0.0})
    if cfg.scoring.cn0_model is None:
        cfg = cfg.updated(**{"cn0_model": default_cn0_model()})
    sample = _sample(epochs, max_epochs)
    if estimate_height:
        start = _conventional_height_offset(sample, tiles, cfg)
        if start is not None:
            cfg = cfg.updated(**{"height_offset_m": start})
    consts = sorted({s.constellation.value for e in sample for s in e.satellites if s.tracked})
    history: list[dict[str, Any]] = []
    n_used = 0
    for _ in range(iterations):
        feats: list[list[float]] = []
        labels: list[float] = []
        untracked: list[float] = []
        z2_num: dict[str, float] = {}
        z2_den: dict[str, float] = {}
        dof_par: dict[str, float] = {}
        d_num = d_den = 0.0
        h_num = h_den = 0.0
        n_height = 0

        n_used = 0
        for ep in sample:
            es = score_epoch(ep, tiles, cfg, thin_step=2, uncovered=False)
            if not es.ok or len(es.cands) == 0:
                continue
            n_used += 1
            w = np.exp(es.loglik - es.loglik.max())
            w /= w.sum()
            a = es.sat
            use = a["use"]
            az, el = a["az_deg"][use], a["el_deg"][use]
            cn0, tr, const = a["cn0_dbhz"][use], a["tracked"][use], a["constellation"][use]
            a_red, a_full = es.cands.masks(az, el)
            q = a_full.astype(np.float64) @ w  # (n_sat,) posterior share of candidates predicting LOS
            soft = q * cfg.scoring.p_max + (1.0 - q) * cfg.scoring.p_min
            rd = ranging_data(cfg, a, use)
            if rd is not None:
                c = es.cands
                h_off = cfg.calibration.height_offset_m or 0.0
                h_ell = c.h_m + h_off
                h0 = float(np.median(h_ell))
                v = ranging_residuals(rd, es.origin_lat_deg, es.origin_lon_deg, h0, c.east_m, c.north_m, h_ell - h0)
                vis = a_full[rd.index].T
                b, _ = clock_offsets(v, vis, rd.group, rd.sigma_m)
                d = v - b
                p, _ = los_probability(cn0, tr, cfg.scoring.cn0_model or default_cn0_model(), p_untracked=cfg.scoring.p_untracked,
                                       el_deg=el, constellation=const)
                pc = p[rd.index][None, :]
                pbb = np.where(vis, cfg.scoring.p_max, cfg.scoring.p_min)
                sig = rd.sigma_m[None, :]
                l1 = np.log(pbb * pc) + log_gauss(d, sig)
                l2 = np.log((1.0 - pbb) * (1.0 - pc)) + log_emg(d, sig, cfg.ranging.nlos_delay_m)
                r = 1.0 / (1.0 + np.exp(np.clip(l2 - l1, -50, 50)))  # P(actual LOS | residual) (n, m)
                soft[rd.index] = w @ r
                wr = w[:, None] * r
                zz = np.sum(wr * (d / sig) ** 2, axis=0)
                ww = np.sum(wr, axis=0)
                # residuals about a clock fitted per group shrink by one each (the position is averaged over the
                # posterior, which puts its own spread back): one parameter per group, shared by its satellites
                cst = const[rd.index]
                for g in np.unique(rd.group):
                    in_g = rd.group == g
                    for c_k in np.unique(cst[in_g]):
                        dof_par[str(c_k)] = dof_par.get(str(c_k), 0.0) + float(np.mean(cst[in_g] == c_k))
                for c_k, z_k, w_k in zip(const[rd.index], zz, ww, strict=True):
                    z2_num[str(c_k)] = z2_num.get(str(c_k), 0.0) + float(z_k)
                    z2_den[str(c_k)] = z2_den.get(str(c_k), 0.0) + float(w_k)
                wn = w[:, None] * (1.0 - r)
                d_num += float(np.sum(wn * np.maximum(d, 0.0)))
                d_den += float(np.sum(wn))
                if estimate_height:
                    up = up_components(rd, es.origin_lat_deg, es.origin_lon_deg, h0)
                    ws = np.sum(wr, axis=0) / rd.sigma_m**2  # (m,) LOS weight of each satellite
                    ds = np.sum(wr * d, axis=0) / rd.sigma_m**2
                    a_s = up.copy()
                    for g in np.unique(rd.group):
                        in_g = rd.group == g
                        if ws[in_g].sum() > 0:
                            a_s[in_g] -= float(ws[in_g] @ up[in_g]) / float(ws[in_g].sum())
                    h_num += float(a_s @ ds)
                    h_den += float((a_s * a_s) @ ws)
                    n_height += 1
            for k in np.flatnonzero(tr & np.isfinite(cn0)):
                row = [1.0, (cn0[k] - _CN0_CENTRE_DBHZ) / 10.0, (el[k] - _EL_CENTRE_DEG) / 30.0]
                row += [1.0 if const[k] == g else 0.0 for g in consts[1:]]
                feats.append(row)
                labels.append(float(soft[k]))
            untracked.extend(float(x) for x in soft[~tr])
        if len(labels) < min_samples:
            raise MatchError(f"self-calibration needs at least {min_samples} tracked satellite-epochs with candidates "
                             f"nearby, got {len(labels)} from {n_used} epochs")
        beta = _fit_logistic(np.asarray(feats), np.clip(np.asarray(labels), 0.0, 1.0))
        # back to the model's units: logit = a0 + a1·c + e·el + offset[constellation]
        a1 = beta[1] / 10.0
        e_coef = beta[2] / 30.0
        a0 = beta[0] - a1 * _CN0_CENTRE_DBHZ - e_coef * _EL_CENTRE_DEG
        offsets = {g: float(np.clip(beta[3 + i], -3.0, 3.0)) for i, g in enumerate(consts[1:])}
        cn0s = np.asarray(feats)[:, 1] * 10.0 + _CN0_CENTRE_DBHZ
        model = CN0Model(form="logistic", coefficients=[float(a0), float(a1)],
                         el_coef_per_deg=float(np.clip(e_coef, -1.0, 1.0)), constellation_offsets=offsets,
                         p_floor=0.02, cn0_range_dbhz=(float(np.floor(cn0s.min())), float(np.ceil(cn0s.max()))))
        p_untr = float(np.clip(np.mean(untracked), 0.02, 0.6)) if untracked else (cfg.scoring.p_untracked or 0.1)
        def shrink(obs: float, par: float) -> float:
            return obs / max(obs - par, 0.25 * obs) if obs > 0 else 1.0

        n_all, d_all = sum(z2_num.values()), sum(z2_den.values())
        scale = math.sqrt(shrink(d_all, sum(dof_par.values())) * n_all / d_all) if d_all > 1.0 else 1.0
        sig0 = cfg.ranging.pr_sigma0_m * scale
        factors = dict(cfg.ranging.pr_sigma_factors)
        for c_k in z2_num:
            if z2_den[c_k] > 5.0:  # enough satellite-epochs of that constellation
                s_k = shrink(z2_den[c_k], dof_par.get(c_k, 0.0))
                f_k = factors.get(c_k, 1.0) * math.sqrt(s_k * z2_num[c_k] / z2_den[c_k]) / scale
                factors[c_k] = float(np.clip(f_k, 0.5, 20.0))
        lam = d_num / d_den if d_den > 1.0 else cfg.ranging.nlos_delay_m
        sig0 = float(np.clip(sig0, 0.1, 20.0))
        lam = float(np.clip(lam, 2.0, 300.0))
        h_new = cfg.calibration.height_offset_m or 0.0
        if estimate_height and h_den > 0.0 and n_height >= MIN_HEIGHT_EPOCHS:
            h_new = float(np.clip(h_new - float(np.clip(h_num / h_den, -MAX_HEIGHT_STEP_M, MAX_HEIGHT_STEP_M)),
                                  -200.0, 200.0))
        cfg = cfg.updated(**{"cn0_model": model, "p_untracked": p_untr, "pr_sigma0_m": sig0,
                                     "pr_sigma_factors": factors, "nlos_delay_m": lam, "height_offset_m": h_new})
        history.append({"cn0_at_p50_dbhz": round(model.threshold_dbhz(), 2), "p_untracked": round(p_untr, 4),
                        "pr_sigma0_m": round(sig0, 3), "nlos_delay_m": round(lam, 2),
                        "pr_sigma_factors": {k: round(v, 2) for k, v in factors.items()},
                        "height_offset_m": round(h_new, 2)})
    assert cfg.scoring.cn0_model is not None and cfg.scoring.p_untracked is not None
    prov = {
        "method": "EM over the 3D model's visibility predictions about the conventional fixes (no truth)",
        "n_epochs": n_used,
        "n_tracked_samples": len(labels),
        "iterations": history,
        "fit_date": datetime.now(UTC).date().isoformat(),
    }
    cfg.scoring.cn0_model.provenance = {**prov, "cn0_at_p50_dbhz": round(cfg.scoring.cn0_model.threshold_dbhz(), 2)}
    return Calibration(cn0_model=cfg.scoring.cn0_model, p_untracked=cfg.scoring.p_untracked, pr_sigma0_m=cfg.ranging.pr_sigma0_m,
                       pr_sigma_factors=cfg.ranging.pr_sigma_factors, nlos_delay_m=cfg.ranging.nlos_delay_m,
                       height_offset_m=cfg.calibration.height_offset_m if estimate_height else None, provenance=prov)
