"""Positioning from pseudoranges, in the core so that the server and the client can place phones' raw
measurements: broadcast navigation data (:mod:`.navdata`), satellite orbits and clocks (:mod:`.orbits`), the
corrections (:mod:`.corrections`), single point positioning (:mod:`.spp`) and the epoch builder that turns an
observation table into epochs (:mod:`.gnssrows`, :mod:`.gnssepochs`, :mod:`.obstable`, :mod:`.signalnoise`).
"""

from shadowmatch.core.gnss.navdata import Nav, read_nav
from shadowmatch.core.gnss.spp import SppOptions, SppSolution, spp

__all__ = ["Nav", "SppOptions", "SppSolution", "read_nav", "spp"]
