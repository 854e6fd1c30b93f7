"""Moved to the core (:mod:`shadowmatch.core.gnss.orbits`): the server and the client compute satellite states for
phones' raw measurements. Re-exported here under the old name."""

from shadowmatch.core.gnss.orbits import *  # noqa: F403
from shadowmatch.core.gnss.orbits import __all__  # noqa: F401
