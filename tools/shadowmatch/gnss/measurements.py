"""Moved to the core (:mod:`shadowmatch.core.gnssrows`): the server and the client build epochs from
phones' raw measurements. Re-exported here under the old name."""

from shadowmatch.core.gnssrows import *  # noqa: F403
from shadowmatch.core.gnssrows import __all__  # noqa: F401
