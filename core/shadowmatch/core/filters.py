"""Matching over time: a causal grid Bayes filter and a particle filter for real time, and a
forward–backward grid smoother for batch work, all on the per-epoch likelihoods of single-epoch matching
(:func:`~shadowmatch.core.likelihood.score_epoch`) and the motion model of :mod:`~shadowmatch.core.motion`.

**Grid filter.** The state is a density on the archive's global grid (:class:`~shadowmatch.core.griddensity.
GridDensity`). Each epoch: move and blur it by the motion step; score the candidates about the initial
fix (or, without one, about the predicted mean); multiply; estimate the posterior mean and covariance.
Cells that are not candidates (indoors) get zero probability. The state is bounded: its window keeps only
cells near the peak, and a density that has spread wider than :data:`~shadowmatch.core.griddensity.
MAX_CELLS` cells (epochs without candidates: outside the archive, no satellites) is dropped and the
filter starts again from the next epoch's likelihood.

**Recovering from a wrong mode.** The prior of every update is a mixture: with probability
``1 − filter_outlier_prob`` the predicted density, else uniform over the search area. The mixture's
uniform part is the filter's own test of its state: the posterior mass it receives is the probability
that the receiver is *not* where the filter thought (the prediction has little mass where this epoch's
likelihood is high). When that mass exceeds ½ the filter has detected a wrong mode; it counts it
(``n_recoveries``) and the update has already moved the state to the epoch's likelihood, so it never
stays worse than single-epoch matching for long.

**Smoother** (``filter='smoother'``, batch): the grid filter forwards over the epochs, then a second grid
filter backwards over the same likelihoods (each epoch scored once); the smoothed density at epoch k is
the forward posterior times the backward prediction from epoch k+1 (which excludes epoch k's own
likelihood, so nothing is counted twice).

**Particle filter.** Particles carry east/north offsets in a fixed local frame; each epoch they are moved
by the motion model, weighted by the log-likelihood of the candidate cell they fall in (indoor cells
weigh zero), and resampled (systematic) when the effective sample size drops below half. If every
particle dies, the filter restarts from the epoch's candidate distribution.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.archive import TileSource
from shadowmatch.core.arrays import F64
from shadowmatch.core.estimates import Estimate
from shadowmatch.core.fix import Fix
from shadowmatch.core.fixes import failed_fix, fix_from_estimate
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.griddensity import GridDensity
from shadowmatch.core.likelihood import EpochScores, prior_loglik, score_epoch
from shadowmatch.core.motion import Step, TrackVelocity, dt_s, step_between
from shadowmatch.core.observations import Epoch
from shadowmatch.core.options import MatchConfig
from shadowmatch.core.uncertainty import weighted_cov

__all__ = ["GridFilter", "ParticleFilter", "run_filter", "smooth"]


def _score(epoch: Epoch, tiles: TileSource, cfg: MatchConfig,
           predicted: tuple[float, float, float] | None) -> EpochScores:
    """Single-epoch scores about the initial fix and the ``predicted`` circle (lat, lon, radius) of a
    filter (either alone when the other is missing), with the initial fix as a Gaussian measurement when
    ``filter_use_initial`` (not already the prior, and no ranging: the pseudoranges that made the fix are
    in the likelihood already)."""
    if epoch.fix is None:
        if predicted is None:
            es = score_epoch(epoch, tiles, cfg)
        else:
            es = score_epoch(epoch, tiles, cfg, origin=predicted[:2], radius_m=predicted[2])
    elif predicted is None:
        es = score_epoch(epoch, tiles, cfg)
    else:
        de, dn, _ = geodetic_to_enu(predicted[0], predicted[1], 0.0, epoch.fix.lat_deg, epoch.fix.lon_deg, 0.0)
        if math.hypot(float(de), float(dn)) <= 2.0 * cfg.max_radius_m:
            es = score_epoch(epoch, tiles, cfg, also=predicted, thin_step=2 if predicted[2] < 30.0 else 1)
        elif predicted[2] < cfg.max_radius_m:  # a confident prediction far from a fix that jumped away
            es = score_epoch(epoch, tiles, cfg, origin=predicted[:2], radius_m=predicted[2])
        else:
            es = score_epoch(epoch, tiles, cfg)
    ranged = bool(es.sat.get("ranging", np.zeros(0, dtype=bool)).any())
    if es.ok and cfg.filter_use_initial and cfg.prior != "initial" and epoch.fix is not None and not ranged:
        es.loglik = es.loglik + prior_loglik(cfg, epoch, es.cands, es.street_azimuth_deg)
    return es


def _estimate(es: EpochScores, lp: F64) -> Estimate:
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


@dataclass
class _Update:
    """One epoch of a grid pass: its scores, the prior and the posterior at its candidates (log, (n,))."""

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

    # --- the pieces -----------------------------------------------------------------------------
    def _moved(self, step: Step) -> GridDensity | None:
        d = self.density
        if d is None:
            return None
        sp = self.spacing_m
        alt = None if step.alt is None else ((step.alt[0] / sp, -step.alt[1] / sp), step.alt[2] / sp, step.alt[3])
        moved = d.moved((step.east_m / sp, -step.north_m / sp), step.sigma_m / sp, alt)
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
        return float(lat), float(lon), min(self.cfg.max_radius_m, max(10.0, 3.0 * sd + 5.0))

    def _prior_at(self, pred: GridDensity | None, es: EpochScores) -> F64:
        """log prior at the candidates: the predicted density's probability of each cell, mixed with a
        uniform share ``filter_outlier_prob`` over the candidates (the recovery from wrong modes)."""
        n = len(es.cands)
        if pred is None:
            return np.full(n, -math.log(n))
        lp = pred.at(es.cands.gx, es.cands.gy) - _logsumexp(pred.lp[np.isfinite(pred.lp)])
        eps = self.cfg.filter_outlier_prob
        return np.logaddexp(math.log1p(-eps) + lp, math.log(eps / n))

    def _advance(self, epoch: Epoch, step: Step | None, weight: float, es: EpochScores | None = None) -> _Update | None:
        """Predict to ``epoch`` by ``step``, score it (unless ``es`` is given), update with its log-likelihood
        times ``weight``; None when the epoch has no candidates (the state is then only the prediction)."""
        pred = self._moved(step) if step is not None else self.density
        if es is None:
            circle = self._predicted_circle(pred) if pred is not None else None
            es = _score(epoch, self.tiles, self.cfg, circle)
        self.prev = epoch
        self.last_scores = es
        if not es.ok:
            self.density = pred
            return None
        self.spacing_m = es.cands.spacing_m
        prior = self._prior_at(pred, es)
        ll = weight * es.loglik
        post = prior + ll
        post = post - _logsumexp(post)
        if pred is not None:
            n = len(es.cands)
            unif = math.log(self.cfg.filter_outlier_prob / n) + ll
            if _logsumexp(unif - _logsumexp(prior + ll)) > math.log(0.5):
                self.n_recoveries += 1
        self.density = GridDensity.from_cells(es.cands.gx, es.cands.gy, post).cropped()
        return _Update(es, prior, post)

    def step_for(self, epoch: Epoch) -> Step | None:
        if self.prev is None:
            return None
        return step_between(self.prev, epoch, self.cfg, self.track.v if self.cfg.motion != "static" else None)

    # --- real time ----------------------------------------------------------------------------------
    def step(self, epoch: Epoch) -> Fix:
        """Filter one more epoch and return its fix."""
        gap = None if self.prev is None else abs(dt_s(self.prev, epoch))
        up = self._advance(epoch, self.step_for(epoch), self.cfg.epoch_weight(gap))
        if up is None:
            return _failed(epoch, self.last_scores, self.cfg, self.name)
        fix = fix_from_estimate(up.es, _estimate(up.es, up.posterior), self.cfg, filter_name=self.name)
        self.track.update(fix.lat_deg, fix.lon_deg, None if epoch.gps_millis is None else epoch.gps_millis / 1000.0)
        return fix


def _failed(e: Epoch, es: EpochScores | None, cfg: MatchConfig, name: str) -> Fix:
    """The failed fix of an epoch a filter could only predict through, with its scoring's reason."""
    reason = es.reason if es is not None and es.reason else "no candidates"
    return failed_fix(e, reason, cfg, n_satellites=es.n_satellites if es is not None else 0, filter_name=name)


def smooth(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig) -> list[Fix]:
    """Forward–backward grid smoothing of one track (time order; see the module docstring)."""
    eps = list(epochs)
    gaps = [abs(dt_s(a, b)) for a, b in itertools.pairwise(eps)]
    near = [min((g for g in (gaps[k - 1] if k else None, gaps[k] if k < len(gaps) else None) if g is not None),
                default=None) for k in range(len(eps))]
    weights = [config.epoch_weight(g) for g in near]
    fwd = GridFilter(tiles, config)
    ups: list[_Update | None] = []
    scores: list[EpochScores | None] = []
    for e, w in zip(eps, weights, strict=True):
        up = fwd._advance(e, fwd.step_for(e), w)
        ups.append(up)
        scores.append(fwd.last_scores)
        if up is not None:
            m = _estimate(up.es, up.posterior)
            lat, lon, _ = enu_to_geodetic(m.east_m, m.north_m, 0.0, up.es.origin_lat_deg, up.es.origin_lon_deg, 0.0)
            fwd.track.update(float(lat), float(lon), None if e.gps_millis is None else e.gps_millis / 1000.0)
    bwd = GridFilter(tiles, config)
    out: list[Fix] = [failed_fix(e, "not smoothed", config) for e in eps]
    nxt: Epoch | None = None
    for k in range(len(eps) - 1, -1, -1):
        e = eps[k]
        step = None if nxt is None else step_between(e, nxt, config, fwd.track.v).reversed()
        up = ups[k]
        pred = bwd._moved(step) if step is not None else bwd.density
        if up is None:
            bwd.density = pred
            out[k] = _failed(e, scores[k], config, "smoother")
            nxt = e
            continue
        bprior = bwd._prior_at(pred, up.es)
        lp = up.posterior + bprior
        out[k] = fix_from_estimate(up.es, _estimate(up.es, lp), config, filter_name="smoother")
        bpost = bprior + weights[k] * up.es.loglik
        bwd.density = GridDensity.from_cells(up.es.cands.gx, up.es.cands.gy, bpost - _logsumexp(bpost)).cropped()
        bwd.spacing_m = up.es.cands.spacing_m
        nxt = e
    return out


class ParticleFilter:
    """Particle filter with a random-walk motion model (see the module docstring)."""

    def __init__(self, tiles: TileSource, config: MatchConfig) -> None:
        self.tiles = tiles
        self.cfg = config
        self.rng = np.random.default_rng(config.seed)
        self.track = TrackVelocity()
        self.frame: tuple[float, float] | None = None  # (lat0, lon0) of the particle frame
        self.xy: F64 | None = None  # (N, 2) east/north [m] in the frame
        self.logw: F64 | None = None
        self.prev: Epoch | None = None

    def _init_from(self, es: EpochScores, oe: float, on: float) -> None:
        n = self.cfg.n_particles
        w = np.exp(es.loglik - es.loglik.max())
        w /= w.sum()
        idx = self.rng.choice(len(w), size=n, p=w)
        jit = (self.rng.random((n, 2)) - 0.5) * es.cands.spacing_m
        self.xy = np.stack([es.cands.east_m[idx] + oe, es.cands.north_m[idx] + on], axis=1) + jit
        self.logw = np.zeros(n)

    def _lookup(self, es: EpochScores, oe: float, on: float) -> F64:
        """Log-likelihood of the candidate cell each particle falls in (−inf: not a candidate)."""
        assert self.xy is not None
        c = es.cands
        # local affine map from (east, north) to global grid cells, from the candidates themselves
        j = int(np.argmin(c.east_m**2 + c.north_m**2))
        sp = c.spacing_m
        gx = np.rint(c.gx[j] + (self.xy[:, 0] - oe - c.east_m[j]) / sp).astype(np.int64)
        gy = np.rint(c.gy[j] - (self.xy[:, 1] - on - c.north_m[j]) / sp).astype(np.int64)
        gx0, gy0 = int(c.gx.min()), int(c.gy.min())
        h, w = int(c.gy.max()) - gy0 + 1, int(c.gx.max()) - gx0 + 1
        raster = np.full((h, w), -np.inf)
        raster[c.gy - gy0, c.gx - gx0] = es.loglik - es.loglik.max()
        ix, iy = gx - gx0, gy - gy0
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.full(len(gx), -np.inf)
        out[ok] = raster[iy[ok], ix[ok]]
        return out

    def step(self, epoch: Epoch) -> Fix:
        cfg = self.cfg
        prev, self.prev = self.prev, epoch
        predicted: tuple[float, float, float] | None = None
        if self.xy is not None and self.frame is not None and self.logw is not None and prev is not None:
            step = step_between(prev, epoch, cfg, self.track.v if cfg.motion != "static" else None)
            n = len(self.xy)
            mean = np.tile([step.east_m, step.north_m], (n, 1))
            sig = np.full(n, step.sigma_m)
            if step.alt is not None:
                alt = self.rng.random(n) < step.alt[3]
                mean[alt] = (step.alt[0], step.alt[1])
                sig[alt] = step.alt[2]
            self.xy = self.xy + mean + self.rng.normal(0.0, 1.0, self.xy.shape) * sig[:, None]
            w = np.exp(self.logw - self.logw.max())
            w /= w.sum()
            m = w @ self.xy
            sd = math.sqrt(float(np.max(w @ (self.xy - m) ** 2)))
            lat, lon, _ = enu_to_geodetic(m[0], m[1], 0.0, self.frame[0], self.frame[1], 0.0)
            predicted = (float(lat), float(lon), min(cfg.max_radius_m, max(10.0, 3.0 * sd + 5.0)))
        es = _score(epoch, self.tiles, cfg, predicted)
        if not es.ok:
            return failed_fix(epoch, es.reason or "no solution", cfg, n_satellites=es.n_satellites,
                              filter_name="particle")
        if self.frame is None:
            self.frame = (es.origin_lat_deg, es.origin_lon_deg)
        oe_a, on_a, _ = geodetic_to_enu(es.origin_lat_deg, es.origin_lon_deg, 0.0, self.frame[0], self.frame[1], 0.0)
        oe, on = float(oe_a), float(on_a)
        if self.xy is None:
            self._init_from(es, oe, on)
        assert self.logw is not None and self.xy is not None
        ll = self._lookup(es, oe, on)
        logw = self.logw + ll
        if not np.any(np.isfinite(logw)):
            self._init_from(es, oe, on)
            assert self.xy is not None
            logw = self._lookup(es, oe, on)
        logw = logw - logw[np.isfinite(logw)].max()
        w = np.exp(logw)
        w /= w.sum()
        pe, pn = float(w @ self.xy[:, 0]), float(w @ self.xy[:, 1])
        cov = weighted_cov(self.xy[:, 0], self.xy[:, 1], w, (pe, pn), es.cands.spacing_m)
        ess = 1.0 / float(np.sum(w * w))
        n = len(w)
        if ess < n / 2:
            u = (self.rng.random() + np.arange(n)) / n
            idx = np.minimum(np.searchsorted(np.cumsum(w), u), n - 1)
            self.xy = self.xy[idx] + self.rng.normal(0.0, 0.1 * es.cands.spacing_m, (n, 2))
            self.logw = np.zeros(n)
        else:
            self.logw = np.log(np.maximum(w, 1e-300))
        j = es.cands.nearest(pe - oe, pn - on)
        est = Estimate(pe - oe, pn - on, float(es.cands.h_m[j]), cov, 1, j, float(es.score[j]))
        fix = fix_from_estimate(es, est, cfg, filter_name="particle")
        self.track.update(fix.lat_deg, fix.lon_deg, None if epoch.gps_millis is None else epoch.gps_millis / 1000.0)
        return fix


def run_filter(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig) -> list[Fix]:
    """Match the epochs (in the given order) with ``config.filter``: 'grid' or 'particle' (causal) or
    'smoother' (forward–backward).

    Each track restarts after a gap longer than ``config.filter_reset_gap_s`` or when time runs
    backwards (a new recording or track in the same input).
    """
    tracks: list[list[Epoch]] = []
    prev: Epoch | None = None
    for e in epochs:
        if prev is None or (prev.gps_millis is not None and e.gps_millis is not None
                            and not 0.0 <= dt_s(prev, e) <= config.filter_reset_gap_s):
            tracks.append([])
        tracks[-1].append(e)
        prev = e
    out: list[Fix] = []
    for track in tracks:
        if config.filter == "smoother":
            out.extend(smooth(track, tiles, config))
            continue
        f: GridFilter | ParticleFilter = GridFilter(tiles, config) if config.filter == "grid" else ParticleFilter(
            tiles, config)
        out.extend(f.step(e) for e in track)
    return out
