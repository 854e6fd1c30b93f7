"""The client's settings: defaults, the API key, headers, timeouts and the retry policy."""

from __future__ import annotations

import os
import random
from dataclasses import dataclass
from typing import TYPE_CHECKING

from shadowmatch.client.errors import ClientError, HTTPStatusError, RateLimitError, TransportError
from shadowmatch.core.errors import InputError
from shadowmatch.core.wire import API_KEY_HEADER

if TYPE_CHECKING:
    import httpx

__all__ = [
    "DEFAULT_MAX_ANSWER_BYTES",
    "DEFAULT_MAX_WORKERS",
    "DEFAULT_TIMEOUT_S",
    "USER_AGENT",
    "Credentials",
    "RetryPolicy",
    "api_key_from_env",
    "base_headers",
    "is_retryable",
    "make_timeout",
]

DEFAULT_TIMEOUT_S = 30.0
"""Default timeout of one request [s] (connecting: at most 10 s)."""
DEFAULT_MAX_WORKERS = 8
"""Default number of concurrent tile downloads."""
DEFAULT_MAX_ANSWER_BYTES = 64 * 1024 * 1024
"""Most bytes the client reads of one answer [bytes] (a tile listed in a manifest: at most its ``size_bytes``);
an answer declaring or sending more is refused (:class:`~shadowmatch.client.errors.ProtocolError`)."""
USER_AGENT = "shadowmatch-client/0.1"


@dataclass(frozen=True)
class RetryPolicy:
    """When and how long to wait before trying a request again.

    Retried: connection errors, timeouts, 5xx, and 429 (after ``Retry-After`` seconds if the server
    sent it, at most ``max_retry_after_s``; a longer wait raises :class:`RateLimitError` at once).
    Never retried: any other 4xx. ``max_attempts`` counts the first try. The n-th retry waits
    ``min(backoff_max_s, backoff_s * 2**(n-1))`` scaled by a random factor in ``[1 - jitter, 1]``.
    """

    max_attempts: int = 4
    backoff_s: float = 0.25
    backoff_max_s: float = 8.0
    jitter: float = 0.5
    max_retry_after_s: float = 60.0

    def __post_init__(self) -> None:
        if self.max_attempts < 1:
            raise InputError(f"max_attempts must be ≥ 1, got {self.max_attempts}")
        if not (0.0 <= self.jitter <= 1.0):
            raise InputError(f"jitter must be in [0, 1], got {self.jitter}")
        if self.backoff_s < 0 or self.backoff_max_s < 0:
            raise InputError("backoff_s and backoff_max_s must be ≥ 0")

    def delay_s(self, retry: int, error: ClientError) -> float | None:
        """Seconds to wait before retry number ``retry`` (1, 2, …) after ``error``; None: do not retry."""
        if retry >= self.max_attempts or not is_retryable(error):
            return None
        if isinstance(error, RateLimitError) and error.retry_after_s is not None:
            if error.retry_after_s > self.max_retry_after_s:
                return None
            return max(0.0, error.retry_after_s)
        base = min(self.backoff_max_s, self.backoff_s * 2.0 ** (retry - 1))
        return base * (1.0 - self.jitter * random.random())


def is_retryable(error: ClientError) -> bool:
    """Connection errors, timeouts, 5xx and 429 are worth retrying; other errors are not."""
    if isinstance(error, TransportError):
        return True
    if isinstance(error, HTTPStatusError):
        return error.status_code >= 500 or error.status_code == 429
    return False


def api_key_from_env(api_key: str | None) -> str | None:
    """``api_key``, else ``$SHADOWMATCH_API_KEY``, else None."""
    return api_key if api_key is not None else (os.environ.get("SHADOWMATCH_API_KEY") or None)


def base_headers() -> dict[str, str]:
    """The headers of every request: user agent and JSON answers. The API key is not among them: it is
    added request by request, for the server's origin only (:class:`Credentials`)."""
    return {"User-Agent": USER_AGENT, "Accept": "application/json"}


_DEFAULT_PORTS = {"http": 80, "https": 443}


def _origin(url: httpx.URL) -> tuple[str, str, int | None]:
    scheme = url.scheme.lower()
    return scheme, url.host.lower(), url.port or _DEFAULT_PORTS.get(scheme)


class Credentials:
    """The API key, sent to the server's origin (scheme, host and port of ``base_url``) and nowhere else.

    :meth:`apply` runs as an httpx request hook, on every request the client sends, redirects included
    (httpx itself strips only ``Authorization`` when a redirect leaves the origin, not ``X-API-Key``): it
    sets ``X-API-Key`` on a request to the origin and removes it from any other, so a redirect to another
    host, port or scheme (``https`` → ``http`` too) never carries the key, and neither does a request for an
    absolute URL elsewhere.
    """

    def __init__(self, api_key: str | None, base_url: str) -> None:
        import httpx

        self._key = api_key or None
        self._origin = _origin(httpx.URL(base_url))

    def apply(self, request: httpx.Request) -> None:
        if self._key is not None and _origin(request.url) == self._origin:
            request.headers[API_KEY_HEADER] = self._key
        else:
            request.headers.pop(API_KEY_HEADER, None)

    async def apply_async(self, request: httpx.Request) -> None:
        """:meth:`apply` for ``httpx.AsyncClient`` (whose hooks are awaited)."""
        self.apply(request)


def make_timeout(timeout: float | httpx.Timeout | None) -> httpx.Timeout:
    """An ``httpx.Timeout``: the one given, or ``timeout`` seconds per request (connecting: at most 10 s)."""
    import httpx  # the client's constructors are the first to need httpx (see shadowmatch.client._base)

    if isinstance(timeout, httpx.Timeout):
        return timeout
    t = DEFAULT_TIMEOUT_S if timeout is None else float(timeout)
    return httpx.Timeout(t, connect=min(t, 10.0))
