"""Moved to the core (:mod:`shadowmatch.core.spp`): the server and the client position phones' raw
measurements. Re-exported here under the old name."""

from shadowmatch.core.spp import *  # noqa: F403
from shadowmatch.core.spp import __all__  # noqa: F401
