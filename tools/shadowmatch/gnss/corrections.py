"""Moved to the core (:mod:`shadowmatch.core.corrections`): the server and the client compute satellite states for
phones' raw measurements. Re-exported here under the old name."""

from shadowmatch.core.corrections import *  # noqa: F403
from shadowmatch.core.corrections import __all__  # noqa: F401
