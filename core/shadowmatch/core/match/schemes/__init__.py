"""The scoring-scheme registry: what ``MatchConfig.scheme``, the CLI's ``--scheme``, the server, the demo and
docs/matching.md all read.

To add a scheme, write one module here whose ``SCHEMES`` holds an object that follows :class:`~.base.Scorer` (a
table per epoch, and whether its score is a log-likelihood), and add the module's name to the list below: one line.
"""

from __future__ import annotations

from typing import Any

from shadowmatch.core.match.schemes.base import SatView, Scorer, ScoreTable
from shadowmatch.core.match.schemes.discrete import DiscreteScheme
from shadowmatch.core.registry import registered

__all__ = ["SCHEMES", "DiscreteScheme", "SatView", "ScoreTable", "Scorer", "scorer_for"]

SCHEMES: dict[str, Scorer] = {s.name: s for s in registered(__name__, (
    "discrete",  # ss22, ss23, ss32, ss33: Wang, Groves & Ziebart 2013
    "probabilistic",  # prob, gn: Ng, Zhang, Wen & Hsu 2021
), "SCHEMES")}
"""Every scoring scheme by name (the order is the docs' and the demo's)."""


def scorer_for(scheme: str, score_matrix: Any = None) -> Scorer:
    """The scheme named ``scheme`` (with a user's own ``score_matrix``, a discrete scheme named ``custom``)."""
    s = SCHEMES[scheme]
    if score_matrix is not None and isinstance(s, DiscreteScheme):
        return DiscreteScheme("custom", s.matrix, True, "a user's own matrix")
    return s
