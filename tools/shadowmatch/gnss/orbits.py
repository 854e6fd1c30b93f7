"""Moved to the core (:mod:`shadowmatch.core.orbits`): the server and the client compute satellite states for
phones' raw measurements. Re-exported here under the old name."""

from shadowmatch.core.orbits import *  # noqa: F403
from shadowmatch.core.orbits import __all__  # noqa: F401
