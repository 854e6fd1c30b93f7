"""Matching: an epoch's candidates, their visibility and scores, a position with its uncertainty and quality, and
the filters over time.

::

    from shadowmatch.core.match import MatchConfig, match_epochs
    fixes = match_epochs(epochs, archive, MatchConfig(motion="drive"))

Where each piece lives: the options (:mod:`.options`), the entry points (:mod:`.matching`), one epoch's
likelihood (:mod:`.likelihood`: :mod:`.candidates`, :mod:`.visibility`, :mod:`.scoring`, :mod:`.ranging`),
estimates and fixes (:mod:`.estimates`, :mod:`.uncertainty`, :mod:`.fix`, :mod:`.fixes`, :mod:`.integrity`),
the filters and the smoother (:mod:`.filters`, :mod:`.motion`, :mod:`.griddensity`), self-calibration
(:mod:`.calibration`), the height datum (:mod:`.datum`) and the Gauss–Newton variant (:mod:`.gaussnewton`).
"""

from shadowmatch.core.match.calibration import Calibration, calibrate
from shadowmatch.core.match.filters import GridFilter, ParticleFilter
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import match_epoch, match_epochs
from shadowmatch.core.match.options import MatchConfig

__all__ = [
    "Calibration",
    "Fix",
    "GridFilter",
    "MatchConfig",
    "ParticleFilter",
    "calibrate",
    "match_epoch",
    "match_epochs",
]
