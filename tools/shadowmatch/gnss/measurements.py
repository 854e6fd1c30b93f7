"""Moved to the core (:mod:`shadowmatch.core.gnss.gnssrows`): the server and the client build epochs from
phones' raw measurements. Re-exported here under the old name."""

from shadowmatch.core.gnss.gnssrows import *  # noqa: F403
from shadowmatch.core.gnss.gnssrows import __all__  # noqa: F401
