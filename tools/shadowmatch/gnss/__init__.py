"""The RTKLIB reference (:mod:`.rtklib_ref`, through ``pyrtklib``): independent satellite positions and single
point positioning that the tests and ``benchmarks/spp.py`` compare the core's GNSS code against.

Everything else of GNSS is in the core: RINEX observation files (:mod:`shadowmatch.core.gnss.rinexobs`),
navigation data, orbits, corrections and SPP (:mod:`shadowmatch.core.gnss`), and the reader of every
observation format (:func:`shadowmatch.core.obs.read_observations`).
"""
