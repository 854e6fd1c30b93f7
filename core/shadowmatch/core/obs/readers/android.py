"""Android GnssLogger text logs (:mod:`shadowmatch.core.obs.android`): the reader of the registry."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from shadowmatch.core.obs.readers.base import ReadOptions

if TYPE_CHECKING:
    from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = ["READER", "AndroidReader"]


class AndroidReader:
    """GnssLogger ``Status``/``Fix``/``Raw`` lines; with navigation data the ``Raw`` lines become epochs with
    pseudoranges and our SPP fix."""

    name = "android"
    title = "Android GnssLogger text"
    needs_nav = False
    uses_nav = True
    options: frozenset[str] = frozenset()

    def sniff(self, head: bytes, path: Path) -> bool:
        from shadowmatch.core.obs.android import looks_like_android

        return looks_like_android(head)

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        from shadowmatch.core.obs.android import read_android

        return read_android(path, stats=stats, nav=options.nav)


READER = AndroidReader()
