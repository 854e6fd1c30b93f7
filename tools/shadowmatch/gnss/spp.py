"""Moved to the core (:mod:`shadowmatch.core.gnss.spp`): the server and the client position phones' raw
measurements. Re-exported here under the old name."""

from shadowmatch.core.gnss.spp import *  # noqa: F403
from shadowmatch.core.gnss.spp import __all__  # noqa: F401
