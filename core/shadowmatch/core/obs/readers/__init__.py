"""The observation-reader registry: what :func:`shadowmatch.core.obs.obsio.detect_format` and
:func:`~shadowmatch.core.obs.obsio.read_observations`, the CLI's ``obs --format`` and ``match --input-format``
and docs/observations.md all read.

To add a format, write one module here with a ``READER`` that follows
:class:`~shadowmatch.core.obs.readers.base.ObservationReader` (a name, ``sniff(head, path)``,
``read(path, options, stats)``, whether it needs navigation data), and add the module's name to the list below:
one line. Keep the module's top-level imports light: the CLI reads the registry at start-up.
"""

from __future__ import annotations

from shadowmatch.core.obs.readers.base import ObservationReader, ReadOptions
from shadowmatch.core.registry import registered

__all__ = ["READERS", "ObservationReader", "ReadOptions", "readable_formats"]

READERS: dict[str, ObservationReader] = {r.name: r for r in registered(__name__, (
    "rinex",  # before the others: a RINEX header is unambiguous
    "jsonl",
    "android",  # before NMEA: GnssLogger logs carry NMEA lines
    "nmea",
), "READER")}
"""Every observation reader by name, in the order detection asks them."""


def readable_formats() -> str:
    """The registered formats for messages: ``"rinex (RINEX 2/3 …), jsonl (JSON Lines epochs), …"``."""
    return ", ".join(f"{r.name} ({r.title})" for r in READERS.values())
