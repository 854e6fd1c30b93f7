"""Matching over time: a causal grid Bayes filter and a particle filter for real time, and a
forward–backward grid smoother for batch work, all on the per-epoch likelihoods of single-epoch matching
(:func:`~shadowmatch.core.match.likelihood.score_epoch`) and the motion model of :mod:`~shadowmatch.core.match.motion`.

**Evidence bounds the state** (after Groves & Adjrad 2018 and Zhong & Groves 2022, whose multi-epoch 3DMA
filters keep their hypothesis space wide enough to hold the conventional solution). A filter whose search
followed only its own prediction could lock onto a wrong street and never see the evidence again. So:

- every epoch's candidates are the union of the region the conventional fix's covariance allows (the
  single-epoch search circle) and the circle holding the filter's prediction, however far apart;
- cells of tiles that the archive does not hold are candidates too, with the area's average sky
  (:mod:`~shadowmatch.core.match.candidates`): the receiver may have left the archive's coverage, and the state
  follows it out on the ranging and conventional-fix evidence instead of sticking to the archive's edge;
- the prior of every update is a mixture of two hypotheses: with probability ``1 − filter_outlier_prob``
  the motion-propagated state, else the **evidence prior**, the conventional fix's Gaussian (its covariance
  plus :data:`EVIDENCE_FLOOR_M`; uniform over the candidates without a fix). The posterior mass the evidence
  part receives is the filter's own test of its state: above ½, the filter had lost the receiver; it counts
  it (``n_recoveries``) and the update has already moved the state to the evidence;
- dead reckoning carries a growing uncertainty (:data:`~shadowmatch.core.match.motion.VELOCITY_BIAS_SIGMA_MPS`:
  a velocity bias whose displacement grows with the time since the last update, beside the per-step noise),
  so after a gap the prediction is no tighter than the evidence.

Each epoch's fix is the posterior's mean and covariance; where more than half of the posterior lies on
uncovered cells, the epoch is outside the archive's coverage and its fix is the conventional one
(``quality='conventional'``, :func:`~shadowmatch.core.match.fixes.outside_coverage`).

**Grid filter.** The state is a density on the archive's global grid (:class:`~shadowmatch.core.match.griddensity.
GridDensity`, mass per grid cell). Each epoch: move and blur it by the motion step; score the candidates;
multiply by the mixture prior; estimate. Indoor cells get zero probability. The state is bounded: its window
keeps only cells near the peak, and a density wider than :data:`~shadowmatch.core.match.griddensity.MAX_CELLS`
cells is dropped (the filter starts again from the next epoch's likelihood).

**Smoother** (``filter='smoother'``, batch): the grid filter forwards, then a second grid filter backwards over
the same likelihoods (each epoch scored once); the smoothed density at epoch k is the forward posterior times
the backward prediction from epoch k+1. It streams: the forward pass keeps a compact copy of each epoch's cells
and likelihoods (no decoded tiles) for at most :data:`SMOOTHER_WINDOW` + :data:`SMOOTHER_LAG` epochs, and
every :data:`SMOOTHER_WINDOW` epochs a backward pass from the newest kept epoch smooths the oldest window
(at least :data:`SMOOTHER_LAG` epochs of future evidence behind each; the last window runs from the track's
end), so memory is bounded whatever the batch's length. Each smoothed fix is also checked forwards against
backwards (:mod:`~shadowmatch.core.match.integrity`): a filter that locked onto a wrong mode in one direction
disagrees with the other, and the fix is then ``poor`` with its covariance widened to hold both.

**Particle filter.** Particles carry east/north offsets in a fixed local frame; each epoch they are moved by
the motion model, weighted by the log-likelihood of the candidate cell they fall in (indoor cells weigh zero),
and resampled (systematic) when the effective sample size drops below half; a share ``filter_outlier_prob``
of the particles is redrawn from the epoch's evidence (its likelihood about the conventional fix) every epoch,
so the cloud too can move to the evidence. If every particle dies, the filter restarts from the epoch's
candidate distribution.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.datum import with_height_offset
from shadowmatch.core.match.estimates import Estimate
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.fixes import (
    OUTSIDE_SHARE,
    conventional_fix,
    fix_from_estimate,
    no_evidence_fix,
    outside_coverage,
    uncovered_share,
)
from shadowmatch.core.match.griddensity import GridDensity
from shadowmatch.core.match.integrity import Check, consistency
from shadowmatch.core.match.likelihood import EpochScores, prior_loglik, score_epoch
from shadowmatch.core.match.motion import VELOCITY_BIAS_SIGMA_MPS, Step, TrackVelocity, dt_s, step_between
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.match.uncertainty import weighted_cov
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import TileSource

__all__ = ["EVIDENCE_FLOOR_M", "SMOOTHER_LAG", "SMOOTHER_WINDOW", "GridFilter", "ParticleFilter", "run_filter",
           "smooth"]

EVIDENCE_FLOOR_M = 5.0
"""σ [m] added per axis to the conventional fix's covariance in the evidence prior: conventional fixes in
street canyons err beyond their formal covariance."""
SMOOTHER_WINDOW = 120
"""Epochs the smoother emits per backward pass."""
SMOOTHER_LAG = 60
"""Epochs of future evidence the backward pass runs over before the first epoch it emits."""


def _score(epoch: Epoch, tiles: TileSource, cfg: MatchConfig,
           predicted: tuple[float, float, float] | None) -> EpochScores:
    """Single-epoch scores over the conventional fix's search region and the ``predicted`` circle (lat, lon,
    radius) of a filter (either alone when the other is missing), with the initial fix as a Gaussian
    measurement when ``filter_use_initial`` (and it is not already the prior). With ranging, the pseudoranges
    that made the conventional fix are in the likelihood already, but through the model's line-of-sight
    predictions: the conventional fix's robust solution is evidence independent of the model's errors, and
    measured, it helps (the static recording's ≤ 2 m across 78 → 83 %, the drive's cross RMS 1.71 → 1.59 m)."""
    if epoch.fix is None:
        es = score_epoch(epoch, tiles, cfg) if predicted is None else score_epoch(
            epoch, tiles, cfg, origin=predicted[:2], radius_m=predicted[2])
    elif predicted is None:
        es = score_epoch(epoch, tiles, cfg)
    else:
        es = score_epoch(epoch, tiles, cfg, also=predicted, thin_step=2 if predicted[2] < 30.0 else 1)
    if es.ok and cfg.filter.use_initial and cfg.prior.mode != "initial" and epoch.fix is not None:
        es.loglik = es.loglik + prior_loglik(cfg, epoch, es.cands, es.street_azimuth_deg)
    return es


def _estimate(es: EpochScores, lp: F64) -> Estimate:
    """The posterior mean and covariance of log masses ``lp`` (n,) over ``es``'s cells."""
    w = np.exp(lp - lp.max())
    w /= w.sum()
    c = es.cands
    pe, pn = float(w @ c.east_m), float(w @ c.north_m)
    cov = weighted_cov(c.east_m, c.north_m, w, (pe, pn), c.spacing_m)
    best = int(np.argmax(lp))
    return Estimate(pe, pn, float(c.h_m[best]), cov, int(np.sum(lp >= lp.max() - 1e-9)), best, float(es.score[best]))


def _logsumexp(x: F64) -> float:
    m = float(np.max(x))
    return m + math.log(float(np.sum(np.exp(x - m)))) if math.isfinite(m) else m


def evidence_prior(es: EpochScores) -> F64:
    """log mass per candidate (n,) of the evidence prior: the conventional fix's Gaussian (covariance plus
    :data:`EVIDENCE_FLOOR_M` per axis) times each cell's area; uniform over the cells (by area) without a fix."""
    c = es.cands
    la = c.area_log
    f = es.epoch.fix
    if f is None:
        return np.asarray(la - _logsumexp(la), dtype=np.float64)
    fe, fn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, es.origin_lat_deg, es.origin_lon_deg, 0.0)
    cov = f.cov_matrix_m2() + np.eye(2) * EVIDENCE_FLOOR_M**2
    inv = np.linalg.inv(cov)
    de = c.east_m - float(fe)
    dn = c.north_m - float(fn)
    q = inv[0, 0] * de * de + 2.0 * inv[0, 1] * de * dn + inv[1, 1] * dn * dn
    norm = -math.log(2.0 * math.pi) - 0.5 * math.log(float(np.linalg.det(cov))) + 2.0 * math.log(c.spacing_m)
    return np.asarray(-0.5 * q + norm + la, dtype=np.float64)


@dataclass
class _Update:
    """One epoch of a grid pass: its scores and the prior and posterior at its cells (log masses, (n,))."""

    es: EpochScores
    prior: F64
    posterior: F64


class GridFilter:
    """Causal grid Bayes filter on the archive's global grid (see the module docstring)."""

    name = "grid"

    def __init__(self, tiles: TileSource, config: MatchConfig) -> None:
        self.tiles = tiles
        self.cfg = config
        self.density: GridDensity | None = None
        self.spacing_m = 1.0
        self.prev: Epoch | None = None
        self.track = TrackVelocity()
        self.n_recoveries = 0
        self.last_scores: EpochScores | None = None
        self.since_update_s = 0.0

    # --- the pieces -----------------------------------------------------------------------------
    def _moved(self, step: Step, dt: float) -> GridDensity | None:
        """The state moved by ``step`` over ``dt`` [s], blurred also by the growth of a velocity bias's
        displacement since the last update (:data:`~shadowmatch.core.match.motion.VELOCITY_BIAS_SIGMA_MPS`)."""
        d = self.density
        if d is None:
            return None
        t1 = self.since_update_s + max(dt, 0.0)
        t0 = self.since_update_s
        bias = VELOCITY_BIAS_SIGMA_MPS * math.sqrt(max(t1 * t1 - t0 * t0, 0.0)) if self.cfg.filter.motion != "static" else 0.0
        sp = self.spacing_m
        sig = math.hypot(step.sigma_m, bias)
        alt = None if step.alt is None else (
            (step.alt[0] / sp, -step.alt[1] / sp), math.hypot(step.alt[2], bias) / sp, step.alt[3])
        moved = d.moved((step.east_m / sp, -step.north_m / sp), sig / sp, alt)
        return None if moved.too_wide else moved

    def _predicted_circle(self, d: GridDensity) -> tuple[float, float, float]:
        """(lat, lon) [deg] of the predicted mean and the radius [m] that holds the prediction: 3σ of its
        wider axis plus 5 m, within [10 m, max_radius_m]."""
        w = np.exp(d.lp - d.lp.max())
        w /= w.sum()
        h, wd = d.shape
        wy, wx = w.sum(axis=1), w.sum(axis=0)
        ys, xs = np.arange(h) + d.gy0 + 0.5, np.arange(wd) + d.gx0 + 0.5
        py, px = float(wy @ ys), float(wx @ xs)
        sd = math.sqrt(max(float(wy @ (ys - py) ** 2), float(wx @ (xs - px) ** 2))) * self.spacing_m
        lon, lat = self.tiles.scheme.pixel_to_lonlat(px, py)
        return float(lat), float(lon), min(self.cfg.search.max_radius_m, max(10.0, 3.0 * sd + 5.0))

    def _prior_parts(self, pred: GridDensity | None, es: EpochScores) -> tuple[F64, F64]:
        """log prior masses at the candidates of the two hypotheses, already weighted: the predicted state
        (× 1 − ε) and the evidence prior (× ε); without a prediction, the uniform prior and nothing."""
        la = es.cands.area_log
        if pred is None:
            return np.asarray(la - _logsumexp(la), dtype=np.float64), np.full(len(la), -np.inf)
        eps = self.cfg.filter.outlier_prob
        lp = pred.at(es.cands.gx, es.cands.gy) - _logsumexp(pred.lp[np.isfinite(pred.lp)]) + la
        return math.log1p(-eps) + lp, math.log(eps) + evidence_prior(es)

    def _prior_at(self, pred: GridDensity | None, es: EpochScores) -> F64:
        """log prior mass at the candidates: the mixture of the prediction and the evidence."""
        a, b = self._prior_parts(pred, es)
        return np.asarray(np.logaddexp(a, b), dtype=np.float64)

    def _advance(self, epoch: Epoch, step: Step | None, weight: float, dt: float = 1.0) -> _Update | None:
        """Predict to ``epoch`` by ``step`` (``dt`` [s] after the previous epoch), score it, update with its
        log-likelihood times ``weight``; None when the epoch has no candidates (the state is then only the
        prediction)."""
        if self.cfg.calibration.height_offset_m is None:  # real time: the datum's prior (a batch resolved it already)
            self.cfg, _ = with_height_offset(self.cfg, self.tiles, [epoch])
        pred = self._moved(step, dt) if step is not None else self.density
        circle = self._predicted_circle(pred) if pred is not None else None
        es = _score(epoch, self.tiles, self.cfg, circle)
        self.prev = epoch
        self.last_scores = es
        if not es.ok:
            self.density = pred
            self.since_update_s += max(dt, 0.0) if step is not None else 0.0
            return None
        self.since_update_s = 0.0
        self.spacing_m = es.cands.spacing_m
        p_pred, p_ev = self._prior_parts(pred, es)
        ll = weight * es.loglik
        prior = np.logaddexp(p_pred, p_ev)
        post = prior + ll
        total = _logsumexp(post)
        post = post - total
        if pred is not None and _logsumexp(p_ev + ll) - total > math.log(0.5):
            self.n_recoveries += 1
        self.density = GridDensity.from_cells(es.cands.gx, es.cands.gy, post).cropped()
        return _Update(es, prior, post)

    def step_for(self, epoch: Epoch) -> Step | None:
        if self.prev is None:
            return None
        return step_between(self.prev, epoch, self.cfg.filter, self.track.v if self.cfg.filter.motion != "static" else None)

    # --- real time ----------------------------------------------------------------------------------
    def step(self, epoch: Epoch) -> Fix:
        """Filter one more epoch and return its fix."""
        gap = None if self.prev is None else abs(dt_s(self.prev, epoch))
        up = self._advance(epoch, self.step_for(epoch), self.cfg.filter.epoch_weight(gap), gap or 0.0)
        if up is None:
            return _no_evidence(self.last_scores, self.cfg, self.name)
        fix = _posterior_fix(up.es, up.posterior, self.cfg, self.name)
        if fix.quality != "conventional":
            self.track.update(fix.lat_deg, fix.lon_deg, _t_s(epoch))
        return fix


def _t_s(e: Epoch) -> float | None:
    return None if e.gps_millis is None else e.gps_millis / 1000.0


def _posterior_fix(es: EpochScores, lp: F64, cfg: MatchConfig, name: str, checks: list[Check] | None = None) -> Fix:
    """The fix of posterior log masses ``lp`` over ``es``'s cells: the conventional fix when the posterior lies
    outside the archive's coverage, else its mean and covariance, checked (:mod:`~shadowmatch.core.match.integrity`)."""
    outside = outside_coverage(es, lp)
    if outside is not None:
        return conventional_fix(es.epoch, outside, cfg, n_satellites=es.n_satellites, filter_name=name)
    return fix_from_estimate(es, _estimate(es, lp), cfg, filter_name=name, checks=checks,
                             outside_share=uncovered_share(es, lp))


def _no_evidence(es: EpochScores | None, cfg: MatchConfig, name: str) -> Fix:
    """The fix of an epoch a filter could only predict through: the conventional fix where there is one."""
    assert es is not None  # every advanced epoch was scored
    return no_evidence_fix(es, cfg, name)


# --- the smoother -----------------------------------------------------------------------------------


@dataclass
class _Kept:
    """What the smoother keeps of one epoch for its backward pass: the epoch, its weight, the step from the
    previous kept epoch's velocity estimate, and (when it had candidates) its compact scores and forward
    posterior; else the reason it had none."""

    epoch: Epoch
    weight: float
    track_v: F64
    es: EpochScores | None
    forward: F64 | None
    failed: Fix | None = None


def _compact(es: EpochScores) -> EpochScores:
    """``es`` without its tiles and satellite arrays, its arrays in float32: what a smoother keeps of an epoch."""
    return EpochScores(es.epoch, es.origin_lat_deg, es.origin_lon_deg, es.cands.detached(),
                       es.score.astype(np.float32), es.loglik.astype(np.float32), {}, es.n_satellites,
                       es.street_azimuth_deg, es.threshold_dbhz, es.reason, es.search_radius_m)


def _backward(kept: list[_Kept], emit: int, cfg: MatchConfig, tiles: TileSource) -> list[Fix]:
    """Smoothed fixes of the first ``emit`` kept epochs: a backward grid filter from the newest kept epoch
    down to the oldest, each emitted epoch's forward posterior times its backward prediction, checked forwards
    against backwards."""
    bwd = GridFilter(tiles, cfg)
    out: list[Fix | None] = [None] * emit
    nxt: Epoch | None = None
    for k in range(len(kept) - 1, -1, -1):
        r = kept[k]
        e = r.epoch
        if nxt is None:
            pred = bwd.density
        else:
            dt = abs(dt_s(e, nxt))
            pred = bwd._moved(step_between(e, nxt, cfg.filter, r.track_v if cfg.filter.motion != "static" else None).reversed(), dt)
        nxt = e
        if r.es is None or r.forward is None:
            bwd.density = pred
            bwd.since_update_s += abs(dt_s(e, kept[k + 1].epoch)) if k + 1 < len(kept) else 0.0
            if k < emit:
                out[k] = r.failed
            continue
        es = r.es
        bwd.since_update_s = 0.0
        bwd.spacing_m = es.cands.spacing_m
        fwd_post = r.forward.astype(np.float64)
        ll = r.weight * es.loglik.astype(np.float64)
        bprior = bwd._prior_at(pred, es)
        bpost = bprior + ll
        bpost -= _logsumexp(bpost)
        if k < emit:
            lp = fwd_post + bprior
            checks = []
            if pred is not None and outside_coverage(es, lp) is None:
                f_est, b_est = _estimate(es, fwd_post), _estimate(es, bpost)
                checks.append(consistency("the backward pass", (f_est.east_m, f_est.north_m), f_est.cov_en_m2,
                                          (b_est.east_m, b_est.north_m), b_est.cov_en_m2))
            out[k] = _posterior_fix(es, lp, cfg, "smoother", checks)
        bwd.density = GridDensity.from_cells(es.cands.gx.astype(np.int64), es.cands.gy.astype(np.int64),
                                             bpost).cropped()
    assert all(f is not None for f in out)
    return [f for f in out if f is not None]


def smooth(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig) -> list[Fix]:
    """Forward–backward grid smoothing of one track (time order; see the module docstring), streamed in
    windows of :data:`SMOOTHER_WINDOW` epochs with :data:`SMOOTHER_LAG` epochs of lookahead."""
    eps = list(epochs)
    gaps = [abs(dt_s(a, b)) for a, b in itertools.pairwise(eps)]
    near = [min((g for g in (gaps[k - 1] if k else None, gaps[k] if k < len(gaps) else None) if g is not None),
                default=None) for k in range(len(eps))]
    fwd = GridFilter(tiles, config)
    kept: list[_Kept] = []
    out: list[Fix] = []
    for k, e in enumerate(eps):
        w = config.filter.epoch_weight(near[k])
        up = fwd._advance(e, fwd.step_for(e), w, gaps[k - 1] if k else 0.0)
        if up is None:
            kept.append(_Kept(e, w, fwd.track.v.copy(), None, None, _no_evidence(fwd.last_scores, config, "smoother")))
        else:
            kept.append(_Kept(e, w, fwd.track.v.copy(), _compact(up.es), up.posterior.astype(np.float32)))
            if outside_coverage(up.es, up.posterior) is None:
                m = _estimate(up.es, up.posterior)
                lat, lon, _ = enu_to_geodetic(m.east_m, m.north_m, 0.0, up.es.origin_lat_deg, up.es.origin_lon_deg, 0.0)
                fwd.track.update(float(lat), float(lon), _t_s(e))
        if len(kept) >= SMOOTHER_WINDOW + SMOOTHER_LAG:
            out.extend(_backward(kept, SMOOTHER_WINDOW, config, tiles))
            del kept[:SMOOTHER_WINDOW]
    if kept:
        out.extend(_backward(kept, len(kept), config, tiles))
    return out


class ParticleFilter:
    """Particle filter with a random-walk motion model (see the module docstring)."""

    def __init__(self, tiles: TileSource, config: MatchConfig) -> None:
        self.tiles = tiles
        self.cfg = config
        self.rng = np.random.default_rng(config.filter.seed)
        self.track = TrackVelocity()
        self.frame: tuple[float, float] | None = None  # (lat0, lon0) of the particle frame
        self.xy: F64 | None = None  # (N, 2) east/north [m] in the frame
        self.logw: F64 | None = None
        self.prev: Epoch | None = None
        self.since_update_s = 0.0

    def _draw(self, es: EpochScores, lp: F64, oe: float, on: float, n: int) -> F64:
        """``n`` particles (n, 2) in the frame drawn from log masses ``lp`` over ``es``'s cells."""
        w = np.exp(lp - lp.max())
        w /= w.sum()
        idx = self.rng.choice(len(w), size=n, p=w)
        cells = np.exp(0.5 * es.cands.area_log[idx])[:, None]  # a thinned cell stands for k × k cells
        jit = (self.rng.random((n, 2)) - 0.5) * es.cands.spacing_m * cells
        return np.stack([es.cands.east_m[idx] + oe, es.cands.north_m[idx] + on], axis=1) + jit

    def _lookup(self, es: EpochScores, oe: float, on: float) -> tuple[F64, np.ndarray]:
        """Log-likelihood of the candidate cell each particle falls in (−inf: not a candidate; a thinned
        cell's value holds for its whole k × k block), and whether that cell is uncovered (N,)."""
        assert self.xy is not None
        c = es.cands
        # local affine map from (east, north) to global grid cells, from the candidates themselves
        j = int(np.argmin(c.east_m**2 + c.north_m**2))
        sp = c.spacing_m
        gx = np.rint(c.gx[j] + (self.xy[:, 0] - oe - c.east_m[j]) / sp).astype(np.int64)
        gy = np.rint(c.gy[j] - (self.xy[:, 1] - on - c.north_m[j]) / sp).astype(np.int64)
        gx0, gy0 = int(c.gx.min()), int(c.gy.min())
        h, w = int(c.gy.max()) - gy0 + 2, int(c.gx.max()) - gx0 + 2
        raster = np.full((h, w), -np.inf)
        unc = np.zeros((h, w), dtype=bool)
        rel = es.loglik - es.loglik.max()
        thinned = c.area_log > 0.0
        for dy, dx in ((1, 1), (1, 0), (0, 1), (0, 0)):  # a 2 × 2 thinned cell covers its block; own cells last
            sel = thinned if (dy or dx) else np.ones(len(c), dtype=bool)
            raster[c.gy[sel] - gy0 + dy, c.gx[sel] - gx0 + dx] = rel[sel]
            unc[c.gy[sel] - gy0 + dy, c.gx[sel] - gx0 + dx] = c.uncovered_mask[sel]
        ix, iy = gx - gx0, gy - gy0
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.full(len(gx), -np.inf)
        out[ok] = raster[iy[ok], ix[ok]]
        out_unc = np.zeros(len(gx), dtype=bool)
        out_unc[ok] = unc[iy[ok], ix[ok]]
        return out, out_unc

    def _move(self, step: Step, dt: float) -> None:
        assert self.xy is not None
        n = len(self.xy)
        t0, t1 = self.since_update_s, self.since_update_s + max(dt, 0.0)
        bias = VELOCITY_BIAS_SIGMA_MPS * math.sqrt(max(t1 * t1 - t0 * t0, 0.0)) if self.cfg.filter.motion != "static" else 0.0
        mean = np.tile([step.east_m, step.north_m], (n, 1))
        sig = np.full(n, math.hypot(step.sigma_m, bias))
        if step.alt is not None:
            alt = self.rng.random(n) < step.alt[3]
            mean[alt] = (step.alt[0], step.alt[1])
            sig[alt] = math.hypot(step.alt[2], bias)
        self.xy = self.xy + mean + self.rng.normal(0.0, 1.0, self.xy.shape) * sig[:, None]

    def step(self, epoch: Epoch) -> Fix:
        if self.cfg.calibration.height_offset_m is None:  # real time: the datum's prior (a batch resolved it already)
            self.cfg, _ = with_height_offset(self.cfg, self.tiles, [epoch])
        cfg = self.cfg
        prev, self.prev = self.prev, epoch
        predicted: tuple[float, float, float] | None = None
        weight = cfg.filter.epoch_weight(None if prev is None else abs(dt_s(prev, epoch)))
        if self.xy is not None and self.frame is not None and self.logw is not None and prev is not None:
            dt = abs(dt_s(prev, epoch))
            self._move(step_between(prev, epoch, cfg.filter, self.track.v if cfg.filter.motion != "static" else None), dt)
            self.since_update_s += dt
            w = np.exp(self.logw - self.logw.max())
            w /= w.sum()
            m = w @ self.xy
            sd = math.sqrt(float(np.max(w @ (self.xy - m) ** 2)))
            lat, lon, _ = enu_to_geodetic(m[0], m[1], 0.0, self.frame[0], self.frame[1], 0.0)
            predicted = (float(lat), float(lon), min(cfg.search.max_radius_m, max(10.0, 3.0 * sd + 5.0)))
        es = _score(epoch, self.tiles, cfg, predicted)
        if not es.ok:
            return no_evidence_fix(es, cfg, "particle")
        self.since_update_s = 0.0
        if self.frame is None:
            self.frame = (es.origin_lat_deg, es.origin_lon_deg)
        oe_a, on_a, _ = geodetic_to_enu(es.origin_lat_deg, es.origin_lon_deg, 0.0, self.frame[0], self.frame[1], 0.0)
        oe, on = float(oe_a), float(on_a)
        uniform = es.cands.area_log - _logsumexp(es.cands.area_log)
        if self.xy is None:
            self.xy = self._draw(es, es.loglik + uniform, oe, on, cfg.filter.n_particles)
            self.logw = np.zeros(cfg.filter.n_particles)
        assert self.logw is not None and self.xy is not None
        # the evidence hypothesis: a share of the particles redrawn from the epoch's likelihood about the
        # conventional fix (the grid filter's mixture prior, by sampling)
        n = len(self.xy)
        k = self.rng.binomial(n, cfg.filter.outlier_prob)
        if k and predicted is not None:
            idx = self.rng.choice(n, size=k, replace=False)
            self.xy[idx] = self._draw(es, evidence_prior(es) + weight * es.loglik, oe, on, k)
            self.logw[idx] = float(np.max(self.logw))
        ll, unc = self._lookup(es, oe, on)
        logw = self.logw + weight * ll
        if not np.any(np.isfinite(logw)):
            self.xy = self._draw(es, es.loglik + uniform, oe, on, n)
            logw, unc = self._lookup(es, oe, on)
        logw = logw - logw[np.isfinite(logw)].max()
        w = np.exp(logw)
        w /= w.sum()
        pe, pn = float(w @ self.xy[:, 0]), float(w @ self.xy[:, 1])
        cov = weighted_cov(self.xy[:, 0], self.xy[:, 1], w, (pe, pn), es.cands.spacing_m)
        ess = 1.0 / float(np.sum(w * w))
        j = es.cands.nearest(pe - oe, pn - on)
        share_out = float(w[unc].sum())
        if ess < n / 2:
            u = (self.rng.random() + np.arange(n)) / n
            idx = np.minimum(np.searchsorted(np.cumsum(w), u), n - 1)
            self.xy = self.xy[idx] + self.rng.normal(0.0, 0.1 * es.cands.spacing_m, (n, 2))
            self.logw = np.zeros(n)
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        if share_out > OUTSIDE_SHARE:
            return conventional_fix(epoch, f"outside the archive's coverage: {share_out:.0%} of the particles lie "
                                    "where the archive has no tiles, the conventional fix stands", cfg,
                                    n_satellites=es.n_satellites, filter_name="particle")
        est = Estimate(pe - oe, pn - on, float(es.cands.h_m[j]), cov, 1, j, float(es.score[j]))
        fix = fix_from_estimate(es, est, cfg, filter_name="particle", outside_share=share_out)
        self.track.update(fix.lat_deg, fix.lon_deg, _t_s(epoch))
        return fix


def run_filter(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig) -> list[Fix]:
    """Match the epochs (in the given order) with ``config.filter.kind``: 'grid' or 'particle' (causal) or
    'smoother' (forward–backward).

    Each track restarts after a gap longer than ``config.filter.reset_gap_s`` or when time runs
    backwards (a new recording or track in the same input).
    """
    tracks: list[list[Epoch]] = []
    prev: Epoch | None = None
    for e in epochs:
        if prev is None or (prev.gps_millis is not None and e.gps_millis is not None
                            and not 0.0 <= dt_s(prev, e) <= config.filter.reset_gap_s):
            tracks.append([])
        tracks[-1].append(e)
        prev = e
    out: list[Fix] = []
    for track in tracks:
        if config.filter.kind == "smoother":
            out.extend(smooth(track, tiles, config))
            continue
        f: GridFilter | ParticleFilter = GridFilter(tiles, config) if config.filter.kind == "grid" else ParticleFilter(
            tiles, config)
        out.extend(f.step(e) for e in track)
    return out
