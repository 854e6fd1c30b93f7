"""RINEX 2.11 / 3.x observation files with their navigation files: the reader of the registry, and
:func:`rinex_epochs`, which turns one observation file and its navigation files into epochs (the file is read
by :mod:`shadowmatch.core.gnss.rinexobs`, the orbits by :mod:`shadowmatch.core.gnss.navdata`, the epochs built
by :func:`shadowmatch.core.gnss.gnssepochs.epochs_from_tables`, the one epoch builder)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.readers.base import ReadOptions

if TYPE_CHECKING:
    from shadowmatch.core.gnss.spp import SppOptions, SppSolution
    from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = ["READER", "RinexReader", "rinex_epochs"]


def rinex_epochs(
    obs_path: str | Path,
    nav_paths: Sequence[str | Path],
    *,
    stats: ReadStats | None = None,
    opts: SppOptions | None = None,
    min_el_deg: float = 0.0,
    include_untracked: bool = True,
    solutions: list[SppSolution] | None = None,
) -> list[Epoch]:
    """Epochs from a RINEX observation file and its navigation files: azimuth, elevation, corrected
    pseudoranges and an SPP fix per epoch (``opts``: the SPP options, default :class:`SppOptions()`).

    ``solutions``: if a list is given, the per-epoch :class:`SppSolution` objects are appended to it.
    """
    from shadowmatch.core.gnss.navdata import read_nav

    return _epochs(Path(obs_path), read_nav(list(nav_paths)), stats, opts=opts, min_el_deg=min_el_deg,
                   include_untracked=include_untracked, solutions=solutions)


def _epochs(obs_path: Path, nav: Any, stats: ReadStats | None, **options: Any) -> list[Epoch]:
    from shadowmatch.core.gnss.gnssepochs import epochs_from_tables
    from shadowmatch.core.gnss.rinexobs import read_obs
    from shadowmatch.core.gnss.spp import SppOptions
    from shadowmatch.core.obs.observations import ReadStats

    if options.get("opts") is None:
        options["opts"] = SppOptions()
    return epochs_from_tables(read_obs(obs_path), nav, stats if stats is not None else ReadStats(), **options)


class RinexReader:
    """RINEX observation files (``RINEX VERSION / TYPE`` = ``O``; plain, gzip, ``.Z`` or Hatanaka). They need
    navigation data for the satellites' positions."""

    name = "rinex"
    title = "RINEX 2/3 observation (plain, gzip or Hatanaka) with navigation files"
    needs_nav = True
    uses_nav = True
    options = frozenset({"opts", "min_el_deg", "include_untracked", "solutions"})

    def sniff(self, head: bytes, path: Path) -> bool:
        from shadowmatch.core.gnss.navdata import rinex_file_type

        kind = rinex_file_type(head)
        if kind == "other":
            first = next((ln for ln in head.split(b"\n") if ln.strip()), b"")
            letter = first[20:21].decode(errors="replace")
            raise ObservationError(f"{path}: a RINEX file of type {letter!r} (meteorological or clock?): only "
                                   "observation and navigation files are read")
        return kind == "obs"

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        if options.nav is None:
            raise ObservationError(
                f"{path}: a RINEX observation file needs navigation data for satellite positions: "
                "pass RINEX navigation files (nav=..., CLI: --nav NAVFILE)"
            )
        return _epochs(path, options.nav, stats, **{k: v for k, v in options.extra.items() if k in self.options})


READER = RinexReader()
