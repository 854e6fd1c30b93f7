"""Shadow matching: the entry points that the CLI, the server and the client SDK call.

::

    from shadowmatch.core.match.matching import MatchConfig, match_epoch, match_epochs
    fix = match_epoch(epoch, archive)                      # one epoch, default config
    fixes = match_epochs(epochs, archive, MatchConfig(scheme="prob", filter="grid"))

One epoch: the likelihood over candidates about the initial fix (:mod:`~shadowmatch.core.match.likelihood`),
a position estimate with its uncertainty (:mod:`~shadowmatch.core.match.estimates`), and for the ``gn`` scheme
a Gauss–Newton refinement (:mod:`~shadowmatch.core.match.gaussnewton`). Over epochs,
:mod:`~shadowmatch.core.match.filters` runs a grid Bayes or particle filter on the same per-epoch likelihoods.

Bad luck (no initial fix, too few satellites above the mask, no candidates near the fix) gives a
:class:`Fix` with ``ok=False`` and a ``reason``; only invalid input raises (:class:`InputError`).

**Default scheme: ``prob``** (Ng et al. 2021, with untracked satellites included at
``p_untracked = 0.1`` and the shipped u-blox C/N0 fit). Chosen on measurements
(``benchmarks/accuracy.py``, docs/matching.md): it was the most robust single-epoch scheme both on the
simulated footpath sites and on the real Tsim Sha Tsui recording, and with a filter or the initial-fix
prior it gave the best results of all; SS33 (the 2013 paper's best) suffers from weak NLOS reflections
that it rewards in the diffraction zone, and its 40 dB-Hz split is receiver-specific too. Every
scheme is one option away (``scheme='ss33'``); ``cn0_model`` takes a receiver's own fit
(``shadowmatch fit-cn0``).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np

from shadowmatch.core.errors import InputError, MatchError
from shadowmatch.core.match.calibration import calibrate
from shadowmatch.core.match.datum import with_height_offset
from shadowmatch.core.match.estimates import estimate_position
from shadowmatch.core.match.filters import run_filter
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.fixes import (
    conventional_fix,
    fix_from_estimate,
    no_evidence_fix,
    outside_coverage,
    uncovered_share,
)
from shadowmatch.core.match.likelihood import EpochScores, score_epoch
from shadowmatch.core.match.options import MatchConfig
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import TileSource

log = logging.getLogger(__name__)

__all__ = [
    "EpochScores",
    "MatchConfig",
    "MatchError",
    "match_epoch",
    "match_epochs",
    "match_scored",
    "no_evidence_fix",
    "score_epoch",
]


def match_scored(es: EpochScores, config: MatchConfig) -> Fix:
    """The single-epoch :class:`Fix` of already scored candidates."""
    if not es.ok:
        return no_evidence_fix(es, config)
    ranged = bool(es.sat.get("ranging", np.zeros(0, dtype=bool)).any())
    lp = es.loglik + es.cands.area_log
    outside = outside_coverage(es, lp)
    if outside is not None:
        return conventional_fix(es.epoch, outside, config, n_satellites=es.n_satellites)
    ranking = es.loglik if (config.prior.mode == "initial" or ranged) else es.score
    estimator = "weighted" if (ranged and config.scoring.estimator == "auto") else config.scoring.resolved_estimator()
    share = uncovered_share(es, lp)
    est = estimate_position(es.cands, ranking, lp, estimator, top_tolerance=config.scoring.top_tolerance)
    est = config.scoring.scorer.refine(es, est, config)
    return fix_from_estimate(es, est, config, outside_share=share)


def match_epoch(epoch: Epoch, tiles: TileSource, config: MatchConfig | None = None) -> Fix:
    """Shadow-match one epoch against a tile source. Never raises for bad luck (see module doc). An automatic
    height offset is the prior of :mod:`~shadowmatch.core.match.datum` (one epoch cannot estimate it)."""
    if not isinstance(epoch, Epoch):
        raise InputError(f"match_epoch needs an Epoch, got {type(epoch).__name__}")
    cfg, _ = with_height_offset(config or MatchConfig(), tiles, [epoch])
    return match_scored(score_epoch(epoch, tiles, cfg), cfg)


def match_epochs(epochs: Sequence[Epoch], tiles: TileSource, config: MatchConfig | None = None) -> list[Fix]:
    """Match a sequence of epochs (time order); with ``config.filter.kind`` ≠ 'none', filter over time."""
    eps = list(epochs)
    for e in eps:
        if not isinstance(e, Epoch):
            raise InputError(f"match_epochs needs Epoch objects, got {type(e).__name__}")
    given = config or MatchConfig()
    cfg, ho = with_height_offset(given, tiles, eps)
    story = f"{ho.offset_m:+.2f} m from {ho.source}"
    if given.calibration.mode == "auto" and given.scoring.cn0_model is None:
        cfg, est = _self_calibrated(eps, tiles, cfg, estimate_height=given.calibration.height_offset_m is None and ho.estimable)
        if est is not None:
            story = f"{est:+.2f} m estimated from the data by self-calibration (its prior: {story})"
    log.info("height offset (model heights → ellipsoidal): %s", story)
    if cfg.filter.kind == "none":
        return [match_epoch(e, tiles, cfg) for e in eps]
    return run_filter(eps, tiles, cfg)


MIN_CALIBRATION_EPOCHS = 30
"""Batches with fewer epochs carrying pseudoranges are matched with the shipped receiver model."""


def _self_calibrated(epochs: Sequence[Epoch], tiles: TileSource, cfg: MatchConfig, *,
                     estimate_height: bool) -> tuple[MatchConfig, float | None]:
    """``cfg`` with the receiver model (and, with ``estimate_height``, the height offset) learnt from
    ``epochs`` (:func:`~shadowmatch.core.match.calibration.calibrate`), or unchanged when they are too few or do not
    calibrate; and the estimated offset (None if not estimated)."""
    n = sum(1 for e in epochs if e.fix is not None and any(s.pr_corrected_m is not None for s in e.satellites))
    if n < MIN_CALIBRATION_EPOCHS:
        return cfg, None
    try:
        cal = calibrate(epochs, tiles, cfg, estimate_height=estimate_height)
    except MatchError as exc:
        log.info("self-calibration skipped: %s", exc)
        return cfg, None
    out = cal.apply(cfg)
    if cal.height_offset_m is not None:
        out = out.updated(**{"height_offset_m": cal.height_offset_m})
    return out, cal.height_offset_m
