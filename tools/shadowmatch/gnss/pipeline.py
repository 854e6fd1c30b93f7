"""RINEX observation + navigation files → :class:`Epoch` objects with azimuth, elevation and an SPP fix.

The epoch builder itself is the core's (:func:`shadowmatch.core.gnss.gnssepochs.epochs_from_tables`), shared with
the Android raw-measurement reader; this module reads the RINEX files and re-exports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from shadowmatch.core.gnss.gnssepochs import epochs_from_tables, visible_satellites
from shadowmatch.core.gnss.spp import SppOptions, SppSolution
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.gnss.rinex import read_nav, read_obs

__all__ = ["epochs_from_tables", "rinex_epochs", "visible_satellites"]


def rinex_epochs(
    obs_path: str | Path,
    nav_paths: Sequence[str | Path],
    *,
    stats: ReadStats | None = None,
    opts: SppOptions = SppOptions(),
    min_el_deg: float = 0.0,
    include_untracked: bool = True,
    solutions: list[SppSolution] | None = None,
) -> list[Epoch]:
    """Epochs from a RINEX observation file and its navigation files (see module docstring).

    ``solutions``: if a list is given, the per-epoch :class:`SppSolution` objects are appended to it.
    """
    st = stats if stats is not None else ReadStats()
    obs = read_obs(obs_path)
    nav = read_nav(list(nav_paths))
    return epochs_from_tables(obs, nav, st, opts=opts, min_el_deg=min_el_deg,
                              include_untracked=include_untracked, solutions=solutions)


