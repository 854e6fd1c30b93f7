"""Observations: the one model of what a receiver saw in an epoch (:mod:`.observations`), its readers (NMEA
:mod:`.nmea`, Android GnssLogger :mod:`.android`, Android raw measurements :mod:`.rawgnss`, JSON Lines) and
:func:`read_observations`, which picks the reader by content (:mod:`.obsio`).

::

    from shadowmatch.core.obs import read_observations
    epochs = read_observations(["drive.nmea", "phone_gnss_log.txt"])
"""

from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, ReadStats, SatelliteObs
from shadowmatch.core.obs.obsio import detect_format, read_observations, write_jsonl

__all__ = [
    "Constellation",
    "Epoch",
    "InitialFix",
    "ReadStats",
    "SatelliteObs",
    "detect_format",
    "read_observations",
    "write_jsonl",
]
