"""The shadowmatch client SDK: cache a region's skymask tiles, match on the device, or ask the server.

::

    from shadowmatch.client import Client

    with Client("http://127.0.0.1:8000") as c:
        c.download_region("synthetic", (lon0, lat0, lon1, lat1))
        fix = c.match(epoch, "synthetic", offline=True, scheme="SS33")

Thin on purpose: it needs numpy, httpx, zstandard, pydantic and platformdirs only (no FastAPI,
uvicorn, trimesh or numba), and imports in well under 300 ms: httpx is imported by the first client
constructed, asyncio by the first use of :class:`AsyncClient`, sqlite3 by the first cache opened.
Errors: :mod:`shadowmatch.client.errors`. Usage guide: ``docs/client.md``.

The modules are private (``_base``: what both clients share, everything but the I/O; ``_sync`` and
``_async``: the two clients; ``_cache``: the tile cache; ``_config``, ``_messages``, ``_download``,
``_ondevice``, ``_progress``: the base's parts); the public names are those re-exported here, and
:mod:`shadowmatch.client.errors`.
"""

from __future__ import annotations

from shadowmatch.client._cache import DEFAULT_MAX_BYTES, CachedTiles, Region, TileCache, default_cache_dir
from shadowmatch.client._config import RetryPolicy
from shadowmatch.client._download import RegionDownload
from shadowmatch.client._nav import NavDownload
from shadowmatch.client._sync import Client
from shadowmatch.client.errors import (
    AuthError,
    BadRequestError,
    CacheError,
    ClientError,
    ConnectError,
    CorruptCacheError,
    HTTPStatusError,
    IntegrityError,
    MissingNavError,
    MissingTilesError,
    NotFoundError,
    ProtocolError,
    RateLimitError,
    ServerError,
    TimeoutError,
    TransportError,
)

TYPE_CHECKING = False
if TYPE_CHECKING:
    from shadowmatch.client._async import AsyncClient


def __getattr__(name: str) -> object:
    # AsyncClient is imported on first use: asyncio costs ~20 ms of import time.
    if name == "AsyncClient":
        from shadowmatch.client._async import AsyncClient

        return AsyncClient
    raise AttributeError(f"module 'shadowmatch.client' has no attribute {name!r}")

__all__ = [
    "DEFAULT_MAX_BYTES",
    "AsyncClient",
    "AuthError",
    "BadRequestError",
    "CacheError",
    "CachedTiles",
    "Client",
    "ClientError",
    "ConnectError",
    "CorruptCacheError",
    "HTTPStatusError",
    "IntegrityError",
    "MissingNavError",
    "MissingTilesError",
    "NavDownload",
    "NotFoundError",
    "ProtocolError",
    "RateLimitError",
    "Region",
    "RegionDownload",
    "RetryPolicy",
    "ServerError",
    "TileCache",
    "TimeoutError",
    "TransportError",
    "default_cache_dir",
]
