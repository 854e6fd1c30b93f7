"""NMEA 0183 logs (:mod:`shadowmatch.core.obs.nmea`): the reader of the registry."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from shadowmatch.core.obs.readers.base import ReadOptions

if TYPE_CHECKING:
    from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = ["READER", "NmeaReader"]


class NmeaReader:
    """NMEA 0183 2.3–4.11: a few ``$ttsss,`` sentences. ``date`` dates logs without RMC/ZDA."""

    name = "nmea"
    title = "NMEA 0183"
    needs_nav = False
    uses_nav = False
    options: frozenset[str] = frozenset()

    def sniff(self, head: bytes, path: Path) -> bool:
        from shadowmatch.core.obs.nmea import looks_like_nmea

        return looks_like_nmea(head)

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        from shadowmatch.core.obs.nmea import read_nmea

        return read_nmea(path, date=options.date, stats=stats)


READER = NmeaReader()
