"""Filtering over epochs: a grid Bayes filter and a particle filter on the per-epoch likelihoods.

Both use the same per-epoch log-likelihood over candidates as single-epoch matching
(:func:`~shadowmatch.core.likelihood.score_epoch`, prior included when ``config.prior == 'initial'``) and a random-walk
motion model whose step σ is ``speed_sigma_mps · dt`` (static receivers: a few cm per epoch); for moving
receivers the state is first moved by a velocity estimated from the filter's own recent estimates.

**Grid filter.** The state is a log-posterior on the archive's global grid (the tile scheme's
pixels, shared by all tiles, so windows shift by whole cells). Each epoch: predict by a Gaussian
blur of the posterior (separable, as two small matrix products, padded so that probability can leave
the old window); score the candidates within the search radius of the predicted mean (or of the
initial fix when the filter is not converged); update; estimate the posterior mean and covariance.
Cells that are not candidates (indoors) get zero probability.

**Particle filter.** Particles carry east/north offsets in a fixed local frame; each epoch they are
moved by the motion model, weighted by the log-likelihood of the candidate cell they fall in
(indoor cells weigh zero), and resampled (systematic) when the effective sample size drops below
half. If every particle dies, the filter restarts from the epoch's candidate distribution.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from shadowmatch.core.archive import TileSource
from shadowmatch.core.arrays import F64
from shadowmatch.core.estimates import Estimate
from shadowmatch.core.fix import Fix
from shadowmatch.core.fixes import failed_fix, fix_from_estimate
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.likelihood import EpochScores, prior_loglik, score_epoch
from shadowmatch.core.observations import Epoch
from shadowmatch.core.options import MatchConfig
from shadowmatch.core.uncertainty import weighted_cov

__all__ = ["GridFilter", "ParticleFilter", "run_filter"]


def _gauss_matrix(n_in: int, pad: int, sigma_cells: float, shift_cells: float = 0.0) -> F64:
    """(n_in + 2·pad, n_in) matrix that shifts and blurs a padded axis:
    out[i] = Σ_j K(i − pad − j − shift) in[j]."""
    i = np.arange(n_in + 2 * pad)[:, None] - pad
    j = np.arange(n_in)[None, :]
    k = np.exp(-0.5 * ((i - j - shift_cells) / sigma_cells) ** 2)
    k /= k.sum(axis=0, keepdims=True)
    return np.asarray(k, dtype=np.float64)


def _weighted_estimate(es: EpochScores, lp: F64) -> Estimate:
    w = np.exp(lp - lp.max())
    w /= w.sum()
    c = es.cands
    pe, pn = float(w @ c.east_m), float(w @ c.north_m)
    cov = weighted_cov(c.east_m, c.north_m, w, (pe, pn), c.spacing_m)
    best = int(np.argmax(lp))
    return Estimate(pe, pn, float(c.h_m[best]), cov, int(np.sum(lp >= lp.max() - 1e-9)), best, float(es.score[best]))


def _score(epoch: Epoch, tiles: TileSource, cfg: MatchConfig, origin: tuple[float, float] | None) -> EpochScores:
    """Single-epoch scores about the initial fix (or ``origin`` when the epoch has none), with the
    initial fix as a Gaussian measurement when ``filter_use_initial`` (and not already the prior)."""
    es = score_epoch(epoch, tiles, cfg, origin=origin)
    if es.ok and cfg.filter_use_initial and cfg.prior != "initial" and epoch.fix is not None:
        es.loglik = es.loglik + prior_loglik(cfg, epoch, es.cands, es.street_azimuth_deg)
    return es


def _dt_s(prev: Epoch | None, cur: Epoch) -> float:
    if prev is None or prev.gps_millis is None or cur.gps_millis is None:
        return 1.0
    return max(0.0, (cur.gps_millis - prev.gps_millis) / 1000.0)


class _Velocity:
    """Velocity [m/s] (east, north) estimated from successive filter estimates, exponentially smoothed;
    zero for static receivers. The prediction moves the state by velocity · dt before blurring, which
    removes the lag of a pure random walk behind a receiver moving along the street."""

    def __init__(self, config: MatchConfig) -> None:
        self.on = config.motion != "static"
        self.v = np.zeros(2)
        self.last: tuple[float, float, float] | None = None  # (lat, lon, t_s)

    def update(self, fix: Fix, t_s: float | None) -> None:
        if not self.on or not fix.ok or fix.lat_deg is None or fix.lon_deg is None or t_s is None:
            return
        if self.last is not None and t_s > self.last[2]:
            e, n, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, 0.0, self.last[0], self.last[1], 0.0)
            dt = t_s - self.last[2]
            vel = np.array([float(e), float(n)]) / dt
            self.v = 0.7 * self.v + 0.3 * vel
        self.last = (fix.lat_deg, fix.lon_deg, t_s)

    def step_m(self, dt: float) -> F64:
        return self.v * dt if self.on else np.zeros(2)


class GridFilter:
    """Grid Bayes filter on the archive's global grid (see the module docstring)."""

    def __init__(self, tiles: TileSource, config: MatchConfig) -> None:
        self.vel = _Velocity(config)
        self.tiles = tiles
        self.cfg = config
        self.lp: F64 | None = None  # log-posterior raster (H, W)
        self.gx0 = 0
        self.gy0 = 0
        self.mean_latlon: tuple[float, float] | None = None
        self.prev: Epoch | None = None

    def _predict(self, dt: float, spacing_m: float) -> None:
        assert self.lp is not None
        sig_m = self.cfg.speed_sigma() * dt
        if sig_m <= 1e-3:
            return
        s = sig_m / spacing_m
        shift = self.vel.step_m(dt) / spacing_m  # cells: +east = +x, +north = −y
        pad = math.ceil(3 * s + float(np.max(np.abs(shift))))
        p = np.exp(self.lp - self.lp.max())
        h, w = p.shape
        ky = _gauss_matrix(h, pad, s, -float(shift[1]))
        kx = _gauss_matrix(w, pad, s, float(shift[0]))
        pb = ky @ p @ kx.T
        self.lp = np.log(pb + 1e-300)
        self.gx0 -= pad
        self.gy0 -= pad

    def step(self, epoch: Epoch) -> Fix:
        cfg = self.cfg
        dt = _dt_s(self.prev, epoch)
        origin = self.mean_latlon if epoch.fix is None else None
        es = _score(epoch, self.tiles, cfg, origin)
        if not es.ok:
            self.prev = epoch
            if self.lp is not None:
                self._predict(dt, 1.0)
            return failed_fix(epoch, es.reason or "no solution", cfg, n_satellites=es.n_satellites, filter_name="grid")
        c = es.cands
        if self.lp is not None:
            self._predict(dt, c.spacing_m)
            assert self.lp is not None
            h, w = self.lp.shape
            ix = c.gx - self.gx0
            iy = c.gy - self.gy0
            inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
            prior = np.full(len(c), -np.inf)
            prior[inside] = self.lp[iy[inside], ix[inside]]
            top = float(np.max(prior)) if np.any(np.isfinite(prior)) else 0.0
            floor = top - 20.0
            prior = np.maximum(prior, floor)
            prior -= top
        else:
            prior = np.zeros(len(c))
        lp = prior + es.loglik
        lp -= lp.max()
        # store the posterior raster over the candidates' bounding box
        gx0, gy0 = int(c.gx.min()), int(c.gy.min())
        raster = np.full((int(c.gy.max()) - gy0 + 1, int(c.gx.max()) - gx0 + 1), -np.inf)
        raster[c.gy - gy0, c.gx - gx0] = lp
        self.lp, self.gx0, self.gy0 = raster, gx0, gy0
        est = _weighted_estimate(es, lp)
        fix = fix_from_estimate(es, est, cfg, filter_name="grid")
        self.vel.update(fix, None if epoch.gps_millis is None else epoch.gps_millis / 1000.0)
        self.mean_latlon = (float(fix.lat_deg or 0.0), float(fix.lon_deg or 0.0))
        self.prev = epoch
        return fix


class ParticleFilter:
    """Particle filter with a random-walk motion model (see the module docstring)."""

    def __init__(self, tiles: TileSource, config: MatchConfig) -> None:
        self.tiles = tiles
        self.cfg = config
        self.rng = np.random.default_rng(config.seed)
        self.vel = _Velocity(config)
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
        dt = _dt_s(self.prev, epoch)
        self.prev = epoch
        origin: tuple[float, float] | None = None
        if self.xy is not None and self.frame is not None and self.logw is not None:
            sig = cfg.speed_sigma() * dt
            self.xy = self.xy + self.vel.step_m(dt)[None, :]
            if sig > 0:
                self.xy = self.xy + self.rng.normal(0.0, sig, self.xy.shape)
            if epoch.fix is None:
                w = np.exp(self.logw - self.logw.max())
                m = (w / w.sum()) @ self.xy
                lat, lon, _ = enu_to_geodetic(m[0], m[1], 0.0, self.frame[0], self.frame[1], 0.0)
                origin = (float(lat), float(lon))
        es = _score(epoch, self.tiles, cfg, origin)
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
        self.vel.update(fix, None if epoch.gps_millis is None else epoch.gps_millis / 1000.0)
        return fix


def run_filter(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig) -> list[Fix]:
    """Filter the epochs (in the given order) with ``config.filter`` ('grid' or 'particle').

    The filter restarts after a gap longer than ``config.filter_reset_gap_s`` or when time runs
    backwards (a new recording or track in the same input).
    """

    def new() -> GridFilter | ParticleFilter:
        return GridFilter(tiles, config) if config.filter == "grid" else ParticleFilter(tiles, config)

    f = new()
    out: list[Fix] = []
    prev: Epoch | None = None
    for e in epochs:
        if prev is not None and prev.gps_millis is not None and e.gps_millis is not None:
            gap_s = (e.gps_millis - prev.gps_millis) / 1000.0
            if gap_s < 0 or gap_s > config.filter_reset_gap_s:
                f = new()
        out.append(f.step(e))
        prev = e
    return out
