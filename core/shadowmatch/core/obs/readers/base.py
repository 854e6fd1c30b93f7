"""What an observation reader is: :class:`ObservationReader` (the protocol every format's reader follows) and
:class:`ReadOptions` (what :func:`shadowmatch.core.obs.obsio.read_observations` hands every reader).

A reader module imports nothing heavy at its top: the CLI builds its ``--format`` choices from the registry
(:data:`shadowmatch.core.obs.readers.READERS`) at start-up, so a reader imports its parser inside ``sniff`` and
``read``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

if TYPE_CHECKING:
    from shadowmatch.core.gnss.navdata import Nav
    from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = ["ObservationReader", "ReadOptions"]


@dataclass(frozen=True)
class ReadOptions:
    """What every reader gets besides the file.

    ``date``: the UTC date for logs that carry none (NMEA without RMC/ZDA). ``nav``: broadcast navigation data
    read once from every navigation file given (None without any). ``extra``: reader-specific options passed
    through :func:`~shadowmatch.core.obs.obsio.read_observations`'s keyword arguments; a reader takes the ones
    it lists in its ``options`` and ignores the rest.
    """

    date: date | None = None
    nav: Nav | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class ObservationReader(Protocol):
    """One observation format.

    ``name``: the registry key, the CLI's ``--format``/``--input-format`` choice and the answer of
    :func:`~shadowmatch.core.obs.obsio.detect_format`. ``title``: what the format is, for messages and
    ``--help``. ``needs_nav``: the format cannot be read without navigation data (satellite orbits);
    ``uses_nav``: it reads more with it (true whenever ``needs_nav`` is). ``options``: the names of the
    reader-specific keyword arguments it takes (:attr:`ReadOptions.extra`).
    """

    name: str
    title: str
    needs_nav: bool
    uses_nav: bool
    options: frozenset[str]

    def sniff(self, head: bytes, path: Path) -> bool:
        """True when ``head`` (the file's first bytes, decompressed when gzip or ``.Z``) is this format. May
        raise :class:`~shadowmatch.core.errors.ObservationError` for a file that is recognisably of this
        family but not readable (e.g. a RINEX meteorological file)."""
        ...

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        """The epochs of one file, counting what was read and skipped in ``stats``."""
        ...
