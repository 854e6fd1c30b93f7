"""Position estimates from scored candidates, and their uncertainty.

Estimators (Wang, Groves & Ziebart 2013, §4):

- ``top_mean``: the mean of all candidates that share the top score (the paper's k-NN variant);
- ``weighted``: the likelihood-weighted mean, weights ``exp(ℓ − max ℓ)`` with ℓ the candidate's
  log-likelihood (``β·score`` for the discrete schemes);
- ``max``: the single best candidate (ties: the one nearest the mean of the tied ones).

Every estimate carries the likelihood-weighted covariance of the candidates about the estimate (plus
the grid's quantisation variance spacing²/12 per axis, :func:`~shadowmatch.core.match.uncertainty.weighted_cov`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import InputError
from shadowmatch.core.match.uncertainty import weighted_cov

if TYPE_CHECKING:
    from shadowmatch.core.match.candidates import CandidateSet

__all__ = ["Estimate", "Estimator", "estimate_position"]

Estimator = Literal["top_mean", "weighted", "max"]


@dataclass(frozen=True)
class Estimate:
    """A position estimate in the candidate frame: ``east_m``, ``north_m`` offsets from the origin,
    ``h_m`` (model datum), ``cov_en_m2`` (2, 2), ``n_top`` tied top candidates, ``best`` index,
    ``score`` the top score."""

    east_m: float
    north_m: float
    h_m: float
    cov_en_m2: F64
    n_top: int
    best: int
    score: float


def estimate_position(
    cands: CandidateSet,
    score: F64,
    loglik: F64,
    estimator: Estimator = "top_mean",
    *,
    top_tolerance: float = 1e-6,
) -> Estimate:
    """Estimate the position from candidate ``score`` (n,) and log-likelihood ``loglik`` (n,).

    The top set is every candidate within ``top_tolerance`` of the best score. The covariance is
    the likelihood-weighted scatter of all candidates about the estimate plus spacing²/12 per axis.
    """
    n = len(cands)
    if n == 0:
        raise InputError("no candidates to estimate a position from")
    s = np.asarray(score, dtype=np.float64)
    ll = np.asarray(loglik, dtype=np.float64)
    if s.shape != (n,) or ll.shape != (n,):
        raise InputError(f"score and loglik must have shape ({n},)")
    top = np.flatnonzero(s >= s.max() - top_tolerance)
    w = np.exp(ll - ll.max())
    w /= w.sum()
    e, nn = cands.east_m, cands.north_m
    if estimator == "top_mean":
        pe, pn = float(e[top].mean()), float(nn[top].mean())
        best = int(top[np.argmin((e[top] - pe) ** 2 + (nn[top] - pn) ** 2)])
    elif estimator == "weighted":
        pe, pn = float(w @ e), float(w @ nn)
        best = int(np.argmax(ll))
    elif estimator == "max":
        me, mn = float(e[top].mean()), float(nn[top].mean())
        best = int(top[np.argmin((e[top] - me) ** 2 + (nn[top] - mn) ** 2)])
        pe, pn = float(e[best]), float(nn[best])
    else:
        raise InputError(f"unknown estimator {estimator!r}; valid: top_mean, weighted, max")
    cov = weighted_cov(e, nn, w, (pe, pn), cands.spacing_m)
    # the height of the estimate: weighted over the top set (ground heights vary little)
    h = float(cands.h_m[top].mean()) if estimator == "top_mean" else float(cands.h_m[best])
    return Estimate(pe, pn, h, cov, len(top), best, float(s[best]))
