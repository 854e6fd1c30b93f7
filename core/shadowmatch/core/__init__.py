"""The shared core of shadowmatch: geodesy, tile math, the tile format, archives, observations,
visibility prediction, scoring and position estimation.

Written once and imported by the client, the server and the worker. It depends on numpy and small
pure libraries only and does no network I/O.
"""

from shadowmatch.core.errors import ShadowMatchError

__all__ = ["ShadowMatchError"]
