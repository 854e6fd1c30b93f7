"""Discrete schemes (Wang, Groves & Ziebart 2013, Figures 8–11): a score matrix, rows the observation class (not
tracked / tracked, or not tracked / weak / strong split at ``cn0_threshold_dbhz``), columns the prediction
(invisible, diffracted, visible). SS22 and SS32 have no diffracted prediction: their diffracted column repeats the
invisible one. A user's own matrix (``MatchConfig.score_matrix``) is a discrete scheme named ``custom``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from shadowmatch.core.match.schemes.base import SatView, ScoreTable, no_refinement

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from shadowmatch.core.arrays import F64
    from shadowmatch.core.match.options import MatchConfig, ScoringOptions

__all__ = ["SCHEMES", "SS22", "SS23", "SS32", "SS33", "DiscreteScheme"]


@dataclass(frozen=True)
class DiscreteScheme:
    """A discrete scheme: ``matrix`` (n_obs_classes, 3); ``uses_diffraction`` whether its diffracted column differs
    from the invisible one."""

    name: str
    matrix: tuple[tuple[float, float, float], ...]
    uses_diffraction: bool
    summary: str = ""
    probabilistic: bool = False
    refine = staticmethod(no_refinement)

    @property
    def n_obs_classes(self) -> int:
        return len(self.matrix)

    def array(self, config: MatchConfig | None = None) -> F64:
        """The matrix (the config's own ``score_matrix`` when it has one)."""
        import numpy as np

        from shadowmatch.core.match.scoring import scheme_matrix

        if config is not None and config.scoring.score_matrix is not None:
            return scheme_matrix(config.scoring.score_matrix)
        return np.asarray(self.matrix, dtype=np.float64)

    def uses_satellite(self, sats: SatView, config: MatchConfig) -> NDArray[np.bool_]:
        import numpy as np

        return np.ones(len(sats.az_deg), dtype=bool)

    def threshold(self, sats: SatView, config: MatchConfig) -> float:
        """The weak/strong split [dB-Hz]: the option, or ``'auto'``: the median C/N0 of the tracked satellites."""
        import numpy as np

        if config.scoring.cn0_threshold_dbhz == "auto":
            c = sats.cn0_dbhz[sats.tracked & np.isfinite(sats.cn0_dbhz)]
            return float(np.median(c)) if len(c) else 40.0
        return float(config.scoring.cn0_threshold_dbhz)

    def table(self, sats: SatView, config: MatchConfig) -> ScoreTable:
        from shadowmatch.core.match.scoring import observation_classes, table_from_matrix

        m = self.array(config)
        thr = self.threshold(sats, config) if m.shape[0] == 3 else None
        oc = observation_classes(sats.tracked, sats.cn0_dbhz, m.shape[0], thr if thr is not None else 40.0)
        return ScoreTable(table_from_matrix(m, oc), None, oc, thr)

    def check(self, config: ScoringOptions) -> None:
        return None


SS22 = DiscreteScheme("ss22", ((1.0, 1.0, 0.0), (0.0, 0.0, 1.0)), False,
                      "2 observation classes × 2 predictions (Wang et al. 2013, Fig. 8)")
SS23 = DiscreteScheme("ss23", ((1.0, 0.5, 0.0), (0.0, 0.5, 1.0)), True,
                      "2 observation classes × 3 predictions, with the diffraction zone (Fig. 9)")
SS32 = DiscreteScheme("ss32", ((1.0, 1.0, 0.0), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0)), False,
                      "not tracked / weak / strong × 2 predictions (Fig. 10)")
SS33 = DiscreteScheme("ss33", ((1.0, 1.0, -1.0), (0.0, 2.0, 0.0), (-1.0, 1.0, 1.0)), True,
                      "not tracked / weak / strong × 3 predictions, the paper's best (Fig. 11)")

SCHEMES = (SS22, SS23, SS32, SS33)
"""What this module registers, in the registry's order."""
