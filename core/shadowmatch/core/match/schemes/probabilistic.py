"""The probabilistic scheme (Ng, Zhang, Wen & Hsu, ION GNSS+ 2021) and its Gauss–Newton variant: ``P_LOS =
P_BB·P_C/N0 + (1 − P_BB)(1 − P_C/N0)`` per satellite, the candidate's score ``Σ log P_LOS`` a log-likelihood
(:func:`~shadowmatch.core.match.scoring.prob_table`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from shadowmatch.core.match.schemes.base import SatView, ScoreTable, no_refinement

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from shadowmatch.core.match.estimates import Estimate
    from shadowmatch.core.match.likelihood import EpochScores
    from shadowmatch.core.match.options import MatchConfig, ScoringOptions

__all__ = ["GN", "PROB", "SCHEMES", "ProbabilisticScheme"]


@dataclass(frozen=True)
class ProbabilisticScheme:
    """Ng et al.'s probabilistic scoring, with ``p_untracked`` for the satellites not tracked."""

    name: str = "prob"
    summary: str = "probabilistic: P(LOS | C/N0) against the prediction (Ng et al. 2021); the default"
    probabilistic: bool = True
    refine = staticmethod(no_refinement)

    def uses_satellite(self, sats: SatView, config: MatchConfig) -> NDArray[np.bool_]:
        import numpy as np

        if config.scoring.p_untracked is None:  # Ng et al.: the received satellites only
            return np.asarray(sats.tracked & np.isfinite(sats.cn0_dbhz))
        return np.ones(len(sats.az_deg), dtype=bool)

    def table(self, sats: SatView, config: MatchConfig) -> ScoreTable:
        from shadowmatch.core.match.scoring import default_cn0_model, los_probability, prob_table, temper

        model = config.scoring.cn0_model or default_cn0_model()
        table, _ = prob_table(
            sats.cn0_dbhz, sats.tracked, model, p_max=config.scoring.p_max, p_min=config.scoring.p_min,
            p_diffracted=config.scoring.p_diffracted, p_untracked=config.scoring.p_untracked, el_deg=sats.el_deg,
            constellation=sats.constellation, weight=config.scoring.shadow_weight,
        )
        p, _ = los_probability(sats.cn0_dbhz, sats.tracked, model, p_untracked=config.scoring.p_untracked,
                               el_deg=sats.el_deg, constellation=sats.constellation)
        return ScoreTable(table, temper(p, config.scoring.shadow_weight))

    def check(self, config: ScoringOptions) -> None:
        if config.score_matrix is not None:
            raise ValueError(f"score_matrix applies to the discrete schemes, not to {self.name!r}")


@dataclass(frozen=True)
class GaussNewtonScheme(ProbabilisticScheme):
    """The probabilistic score, then Ng et al.'s Gauss–Newton refinement on the smooth boundary test
    (:mod:`shadowmatch.core.match.gaussnewton`)."""

    name: str = "gn"
    summary: str = "probabilistic, refined by Gauss–Newton on a smooth boundary (Ng et al. 2021)"

    def refine(self, es: EpochScores, est: Estimate, config: MatchConfig) -> Estimate:
        from shadowmatch.core.geodesy import geodetic_to_enu
        from shadowmatch.core.match.estimates import Estimate
        from shadowmatch.core.match.gaussnewton import gauss_newton_refine

        start = (est.east_m, est.north_m)
        if config.scoring.gn_start == "initial":
            start = (0.0, 0.0)
            if es.epoch.fix is not None:
                e0, n0, _ = geodetic_to_enu(es.epoch.fix.lat_deg, es.epoch.fix.lon_deg, 0.0, es.origin_lat_deg,
                                            es.origin_lon_deg, 0.0)
                start = (float(e0), float(n0))
        e, n, cov, _ = gauss_newton_refine(es, config, start)
        j = es.cands.nearest(e, n)
        return Estimate(e, n, float(es.cands.h_m[j]), cov, 1, j, float(es.score[j]))


PROB = ProbabilisticScheme()
GN = GaussNewtonScheme()

SCHEMES = (PROB, GN)
"""What this module registers, in the registry's order."""
