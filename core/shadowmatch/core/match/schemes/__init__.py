"""The scoring-scheme registry: what ``MatchConfig.scheme``, the CLI's ``--scheme``, the server, the demo and
docs/matching.md all read.

To add a scheme, write one module here with an object that follows :class:`~.base.Scorer` (a table per epoch, and
whether its score is a log-likelihood), and add it to :data:`SCHEMES` below: one line.
"""

from __future__ import annotations

from typing import Any

from shadowmatch.core.match.schemes.base import SatView, Scorer, ScoreTable
from shadowmatch.core.match.schemes.discrete import SS22, SS23, SS32, SS33, DiscreteScheme
from shadowmatch.core.match.schemes.probabilistic import GN, PROB

__all__ = ["SCHEMES", "DiscreteScheme", "SatView", "ScoreTable", "Scorer", "scorer_for"]

SCHEMES: dict[str, Scorer] = {s.name: s for s in (
    SS22, SS23, SS32, SS33,  # Wang, Groves & Ziebart 2013
    PROB, GN,  # Ng, Zhang, Wen & Hsu 2021
)}
"""Every scoring scheme by name (the order is the docs' and the demo's)."""


def scorer_for(scheme: str, score_matrix: Any = None) -> Scorer:
    """The scheme named ``scheme`` (with a user's own ``score_matrix``, a discrete scheme named ``custom``)."""
    s = SCHEMES[scheme]
    if score_matrix is not None and isinstance(s, DiscreteScheme):
        return DiscreteScheme("custom", s.matrix, True, "a user's own matrix")
    return s
