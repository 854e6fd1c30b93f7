"""GNSS processing for shadowmatch: RINEX observation and navigation files, broadcast orbits,
corrections and single point positioning (SPP), and the reader of every observation format.

::

    from shadowmatch.gnss import read_observations
    epochs = read_observations(["rover.obs"], nav=["brdc.nav"])   # also NMEA, Android, JSON Lines

The core (:mod:`shadowmatch.core.obs.obsio`) reads the formats that need no orbits; RINEX is read here.
"""

from shadowmatch.gnss.io import read_observations

__all__ = ["read_observations"]
