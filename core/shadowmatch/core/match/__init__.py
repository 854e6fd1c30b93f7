"""Matching: an epoch's candidates, their visibility and scores, a position with its uncertainty and quality, and
the filters over time.

::

    from shadowmatch.core.match import MatchConfig, match_epochs
    fixes = match_epochs(epochs, archive, MatchConfig(motion="drive"))

Where each piece lives: the options (:mod:`.options`), the entry points (:mod:`.matching`), one epoch's
likelihood (:mod:`.likelihood`: :mod:`.candidates`, :mod:`.visibility`, :mod:`.scoring` and the scheme registry
:mod:`.schemes`, :mod:`.ranging`), estimates and fixes (:mod:`.estimates`, :mod:`.uncertainty`, :mod:`.fix`,
:mod:`.fixes`, :mod:`.integrity`), the filters and the smoother (:mod:`.filters`, :mod:`.motion`,
:mod:`.griddensity`), self-calibration (:mod:`.calibration`), the height datum (:mod:`.datum`) and the
Gauss–Newton variant (:mod:`.gaussnewton`).

The names below are imported on first use (the package imports none of its modules by itself: a client that
needs one module does not pay for the others, and no import circle can form through here)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.core.match.calibration import Calibration, calibrate
    from shadowmatch.core.match.filters import GridFilter, ParticleFilter
    from shadowmatch.core.match.fix import Fix
    from shadowmatch.core.match.matching import match_epoch, match_epochs
    from shadowmatch.core.match.options import MatchConfig
    from shadowmatch.core.match.schemes import SCHEMES

__all__ = ["SCHEMES", "Calibration", "Fix", "GridFilter", "MatchConfig", "ParticleFilter", "calibrate", "match_epoch", "match_epochs"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "Calibration" or name == "calibrate":
        from shadowmatch.core.match import calibration

        return getattr(calibration, name)
    if name == "GridFilter" or name == "ParticleFilter":
        from shadowmatch.core.match import filters

        return getattr(filters, name)
    if name == "Fix":
        from shadowmatch.core.match import fix

        return getattr(fix, name)
    if name == "match_epoch" or name == "match_epochs":
        from shadowmatch.core.match import matching

        return getattr(matching, name)
    if name == "MatchConfig":
        from shadowmatch.core.match import options

        return getattr(options, name)
    if name == "SCHEMES":
        from shadowmatch.core.match import schemes

        return getattr(schemes, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
