"""Observations: the one model of what a receiver saw in an epoch (:mod:`.observations`), the registry of its
readers (:data:`.readers.READERS`: JSON Lines, NMEA :mod:`.nmea`, Android GnssLogger :mod:`.android` and
:mod:`.rawgnss`, RINEX) and :func:`read_observations`, which picks the reader by content (:mod:`.obsio`).

::

    from shadowmatch.core.obs import read_observations
    epochs = read_observations(["drive.nmea", "phone_gnss_log.txt"])
    epochs = read_observations(["rover.obs"], nav=["rover.nav"])

The names below are imported on first use (the package imports none of its modules by itself: a client that
needs one module does not pay for the others, and no import circle can form through here)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, ReadStats, SatelliteObs
    from shadowmatch.core.obs.obsio import detect_format, read_jsonl, read_observations, write_jsonl
    from shadowmatch.core.obs.readers import READERS

__all__ = ["READERS", "Constellation", "Epoch", "InitialFix", "ReadStats", "SatelliteObs", "detect_format",
           "read_jsonl", "read_observations", "write_jsonl"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name in ("Constellation", "Epoch", "InitialFix", "ReadStats", "SatelliteObs"):
        from shadowmatch.core.obs import observations

        return getattr(observations, name)
    if name in ("detect_format", "read_jsonl", "read_observations", "write_jsonl"):
        from shadowmatch.core.obs import obsio

        return getattr(obsio, name)
    if name == "READERS":
        from shadowmatch.core.obs import readers

        return readers.READERS
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
