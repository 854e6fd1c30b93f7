"""What a scoring scheme is: the :class:`Scorer` protocol that the registry (:mod:`shadowmatch.core.match.schemes`)
holds, and the per-epoch :class:`ScoreTable` a scorer returns.

A scheme turns one epoch's satellites into a per-satellite table ``T`` (n_sat, 3): the score each satellite earns
at a candidate where it is predicted invisible, diffracted or visible (columns 0, 1, 2). Matching sums the rows
over the satellites with two matrix products (:func:`~shadowmatch.core.match.scoring.score_from_masks`). A
*probabilistic* scheme's table holds log-probabilities: its score is a log-likelihood, the ranging term joins it
with the scheme's P(LOS | C/N0) (``p_los``), and a cell outside the archive's coverage gets the mixture of the
area's predictions; a discrete scheme's score is tempered (``score_temperature``) into a log-likelihood, and an
uncovered cell gets its expected score.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:  # the registry is read by the CLI at start-up: nothing here imports numpy or pydantic
    import numpy as np
    from numpy.typing import NDArray

    from shadowmatch.core.arrays import F64
    from shadowmatch.core.match.estimates import Estimate
    from shadowmatch.core.match.likelihood import EpochScores
    from shadowmatch.core.match.options import MatchConfig, ScoringOptions

__all__ = ["SatView", "ScoreTable", "Scorer"]


@dataclass(frozen=True)
class SatView:
    """The scored satellites of an epoch, as arrays (n_sat,): ``az_deg``, ``el_deg``, ``cn0_dbhz`` (NaN where
    unknown), ``tracked`` and ``constellation`` (its RINEX letter)."""

    az_deg: F64
    el_deg: F64
    cn0_dbhz: F64
    tracked: NDArray[np.bool_]
    constellation: NDArray[np.str_]


@dataclass
class ScoreTable:
    """A scheme's answer for one epoch: ``table`` (n_sat, 3) scores per prediction (invisible, diffracted, visible);
    ``p_los`` (n_sat,) the probability that each satellite is in line of sight given its observation, for the
    ranging term (None: the scheme has none, ranging uses ½); ``obs_class`` (n_sat,) the observation class of a
    discrete scheme and its C/N0 ``threshold_dbhz`` (for plots and results)."""

    table: F64
    p_los: F64 | None = None
    obs_class: NDArray[np.int64] | None = None
    threshold_dbhz: float | None = None


class Scorer(Protocol):
    """A scoring scheme. ``name`` is what ``MatchConfig.scheme``, the CLI and the server accept; ``probabilistic``
    says whether its score is a log-likelihood (see the module docstring); ``summary`` is one line for ``--help``
    and the docs."""

    @property
    def name(self) -> str: ...

    @property
    def probabilistic(self) -> bool: ...

    @property
    def summary(self) -> str: ...

    def table(self, sats: SatView, config: MatchConfig) -> ScoreTable:
        """The epoch's per-satellite table."""
        ...

    def uses_satellite(self, sats: SatView, config: MatchConfig) -> NDArray[np.bool_]:
        """Which satellites above the mask the scheme can score (n_sat,)."""
        ...

    def refine(self, es: EpochScores, est: Estimate, config: MatchConfig) -> Estimate:
        """A single-epoch estimate refined by the scheme's own method (most return ``est``)."""
        ...

    def check(self, config: ScoringOptions) -> None:
        """Raise ``ValueError`` if ``config`` does not suit the scheme (e.g. an own score matrix with a
        probabilistic scheme)."""
        ...


def no_refinement(es: Any, est: Estimate, config: Any) -> Estimate:
    """The ``refine`` of schemes without their own: the estimate as it is."""
    return est
