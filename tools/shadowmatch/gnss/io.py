"""One entry point for every observation format: the core's readers plus RINEX with navigation files."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from datetime import date
from pathlib import Path
from typing import Any

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import read_nav
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.obs.obsio import classify_paths, read_file

__all__ = ["read_observations"]

log = logging.getLogger(__name__)


def read_observations(
    paths: str | Path | Sequence[str | Path],
    format: str | None = None,
    *,
    nav: Sequence[str | Path] = (),
    date: date | None = None,
    stats: ReadStats | None = None,
    **rinex_options: Any,
) -> list[Epoch]:
    """Epochs from any mix of observation files, sorted by time.

    ``format``: force one of :data:`shadowmatch.core.obs.obsio.FORMATS` for every path (default: detect each
    file's format). ``nav``: RINEX navigation files for RINEX observation files and Android logs' Raw lines
    (navigation files found among ``paths`` are used too). ``date``: the UTC date for NMEA logs without RMC/ZDA.
    ``rinex_options`` go to :func:`shadowmatch.gnss.pipeline.rinex_epochs` (e.g. ``min_el_deg``). Counts
    go to ``stats``.
    """
    from shadowmatch.gnss.pipeline import rinex_epochs

    kinds, found_nav = classify_paths(paths, format)
    nav_paths = [Path(x) for x in nav] + found_nav
    st = stats if stats is not None else ReadStats()
    out: list[Epoch] = []
    android_nav = read_nav(nav_paths) if nav_paths and any(k == "android" for _, k in kinds) else None
    for p, k in kinds:
        fst = ReadStats()
        if k == "android":
            out.extend(read_file(p, k, date=date, stats=fst, nav=android_nav))
        elif k == "rinex_obs":
            if not nav_paths:
                raise ObservationError(
                    f"{p}: a RINEX observation file needs navigation data for satellite positions: "
                    "pass RINEX navigation files (nav=..., CLI: --nav NAVFILE)"
                )
            out.extend(rinex_epochs(p, nav_paths, stats=fst, **rinex_options))
        else:
            out.extend(read_file(p, k, date=date, stats=fst))
        log.info("%s (%s): %s", p, k, fst.summary())
        st.merge(fst)
    out.sort(key=lambda e: e.gps_millis or 0.0)
    return out
