"""The client SDK's exceptions: one branch of the shadowmatch exception tree.

Everything the SDK raises on purpose derives from :class:`ClientError`, itself a
:class:`~shadowmatch.core.errors.ShadowMatchError`; errors of the shared core (bad input, corrupt tile
payloads, matching failures) keep their own classes from :mod:`shadowmatch.core.errors`.

::

    ShadowMatchError                    (shadowmatch.core.errors)
    └── ClientError                     anything the client SDK raises on purpose
        ├── TransportError              no HTTP response arrived (retried with backoff)
        │   ├── ConnectError            cannot connect: server down, refused, DNS   (also a ConnectionError)
        │   └── TimeoutError            no response within the timeout              (also a builtins.TimeoutError)
        ├── HTTPStatusError             the server answered with an error status (.status_code, .detail)
        │   ├── BadRequestError         400 / 422: the request was invalid (never retried)
        │   ├── AuthError               401 no or wrong API key, 403 the key may not do this
        │   ├── NotFoundError           404: no such dataset or tile
        │   ├── RateLimitError          429: too many requests (.retry_after_s; retried after Retry-After)
        │   └── ServerError             5xx: the server failed (retried with backoff)
        ├── ProtocolError               a 2xx answer that is not what the API promises (bad JSON, bad tile)
        │   └── IntegrityError          a downloaded tile fails its checksum or its ETag
        ├── CacheError                  the on-disk cache cannot be read or written, or is over budget
        │   └── CorruptCacheError       a cached tile fails verification (the file has been deleted)
        ├── MissingTilesError           offline matching needs tiles that are not in the cache (.tiles)
        └── MissingNavError             raw measurements of times no cached ephemeris covers (.times)

Retries: connection errors, timeouts, 5xx and 429 are retried with exponential backoff and jitter
(429 waits for ``Retry-After``); any other 4xx fails at once. Every message says what was wrong and
what to do about it.
"""

from __future__ import annotations

import builtins
from collections.abc import Iterable
from typing import Any

from shadowmatch.core.errors import ShadowMatchError

__all__ = [
    "AuthError",
    "BadRequestError",
    "CacheError",
    "ClientError",
    "ConnectError",
    "CorruptCacheError",
    "HTTPStatusError",
    "IntegrityError",
    "MissingNavError",
    "MissingTilesError",
    "NotFoundError",
    "ProtocolError",
    "RateLimitError",
    "ServerError",
    "TimeoutError",
    "TransportError",
]


class ClientError(ShadowMatchError):
    """Base of every error the client SDK raises on purpose."""


class TransportError(ClientError):
    """The request got no HTTP response (connection failed, timed out, dropped)."""


class ConnectError(TransportError, ConnectionError):
    """Cannot connect to the server (down, refused, unknown host)."""


class TimeoutError(TransportError, builtins.TimeoutError):
    """No response within the client's timeout."""


class HTTPStatusError(ClientError):
    """The server answered with an error status.

    ``status_code`` the HTTP status, ``detail`` the server's error message (its JSON ``detail`` or
    the body's first 300 characters), ``url`` the request URL.
    """

    def __init__(self, message: str, *, status_code: int, detail: str = "", url: str = "") -> None:
        super().__init__(message)
        self.status_code = status_code
        self.detail = detail
        self.url = url


class BadRequestError(HTTPStatusError):
    """400 or 422: the request was invalid (wrong parameters or body); never retried."""


class AuthError(HTTPStatusError):
    """401 (no or wrong API key) or 403 (the key is not allowed to do this)."""


class NotFoundError(HTTPStatusError):
    """404: the server has no such dataset or tile."""


class RateLimitError(HTTPStatusError):
    """429: too many requests. ``retry_after_s`` is the server's ``Retry-After`` [s], if it sent one."""

    def __init__(self, message: str, *, retry_after_s: float | None = None, **kw: Any) -> None:
        super().__init__(message, **kw)
        self.retry_after_s = retry_after_s


class ServerError(HTTPStatusError):
    """5xx: the server failed; retried with backoff before this is raised."""


class ProtocolError(ClientError):
    """A successful answer that is not what the API promises (bad JSON, wrong shape, bad tile)."""


class IntegrityError(ProtocolError):
    """A downloaded tile fails its checksum or does not match its ETag (fetched twice before this)."""


class CacheError(ClientError):
    """The on-disk tile cache cannot be read or written, or a region does not fit its byte budget."""


class CorruptCacheError(CacheError):
    """A cached tile failed verification on read; the file has been deleted (fetch it again)."""


class MissingTilesError(ClientError):
    """Matching needs tiles that are not in the cache (raised by ``offline=True``).

    ``dataset`` the dataset id, ``tiles`` the missing tiles as ``"z/x/y"`` strings, sorted.
    """

    def __init__(self, dataset: str, tiles: Iterable[object]) -> None:
        self.dataset = dataset
        self.tiles = sorted({str(t) for t in tiles})
        shown = ", ".join(self.tiles[:8]) + (f", … ({len(self.tiles)} in all)" if len(self.tiles) > 8 else "")
        super().__init__(
            f"dataset {dataset!r}: {len(self.tiles)} tile(s) needed for matching are not in the cache: "
            f"{shown}. Download them with Client.download_region(...) or match with offline=False."
        )


class MissingNavError(ClientError):
    """Matching raw measurements on the device needs broadcast navigation data for their times, and the
    cache holds none that covers them (``times``: the UTC instants); ``download_nav()`` fetches the
    server's."""

    def __init__(self, times: Iterable[Any], coverage: str) -> None:
        self.times = list(times)
        shown = ", ".join(f"{t:%Y-%m-%dT%H:%M:%SZ}" for t in self.times[:5])
        more = f" and {len(self.times) - 5} more" if len(self.times) > 5 else ""
        super().__init__(
            f"no cached broadcast ephemeris covers {len(self.times)} raw epoch(s) ({shown}{more}); the cache holds "
            f"{coverage}: call download_nav() (or download_region(..., nav=True)) while online")
