"""Optional API keys (``X-API-Key``) and a per-key token-bucket rate limit.

Keys are compared with :func:`hmac.compare_digest` against every configured key (no early exit, so
the time taken does not depend on which key matched), and are never logged: the rate limiter and the
logs only see a key's index (``key0``, ``key1``, …). Without configured keys, authentication is off
and the rate limit is kept per client address.
"""

from __future__ import annotations

import hmac
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence

from shadowmatch.core.wire import API_KEY_HEADER
from shadowmatch.server.errors import AuthInvalidError, AuthMissingError, RateLimitedError

__all__ = ["API_KEY_HEADER", "KeyChecker", "TokenBucketLimiter"]


class KeyChecker:
    """Checks ``X-API-Key`` values against the configured keys (bytes)."""

    def __init__(self, keys: list[bytes]) -> None:
        self._keys = [k for k in keys if k]

    @property
    def enabled(self) -> bool:
        return bool(self._keys)

    def check_all(self, presented: Sequence[str]) -> str | None:
        """:meth:`check` for every ``X-API-Key`` field line of a request, as both the routes and the tile
        fast path read them: none is a missing key (401), more than one is refused (403: a singleton header
        given twice is ambiguous, and which copy a proxy or a framework picks differs)."""
        if not self._keys:
            return None
        if len(presented) > 1:
            raise AuthInvalidError(f"send one {API_KEY_HEADER} header, not {len(presented)}")
        return self.check(presented[0] if presented else None)

    def check(self, presented: str | None) -> str | None:
        """The caller's key label (``'key0'``, …), None when auth is off.

        Raises :class:`AuthMissingError` (401) without a key and :class:`AuthInvalidError` (403) for a wrong one.
        """
        if not self._keys:
            return None
        if presented is None or presented == "":
            raise AuthMissingError(f"this server needs an API key in the {API_KEY_HEADER} header")
        value = presented.encode("utf-8", "surrogateescape")
        match = -1
        for i, key in enumerate(self._keys):
            if hmac.compare_digest(value, key):  # no break: same work whichever key matches
                match = i
        if match < 0:
            raise AuthInvalidError(f"the {API_KEY_HEADER} header does not hold a valid API key")
        return f"key{match}"


class TokenBucketLimiter:
    """Token buckets per caller: ``rate_per_s`` tokens a second, at most ``burst`` saved up.

    Thread-safe. At most ``max_callers`` buckets are kept (least recently used dropped: a dropped
    caller starts again with a full bucket). ``rate_per_s == 0`` disables the limit.
    """

    def __init__(self, rate_per_s: float, burst: int, *, max_callers: int = 100_000,
                 clock: object = time.monotonic) -> None:
        self.rate_per_s = float(rate_per_s)
        self.burst = float(max(1, burst))
        self._max = max_callers
        self._clock = clock
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.rate_per_s > 0

    def take(self, caller: str) -> None:
        """Spend one token of ``caller``; raises :class:`RateLimitedError` with ``Retry-After`` when empty."""
        if not self.enabled:
            return
        now = self._clock()  # type: ignore[operator]
        with self._lock:
            tokens, last = self._buckets.pop(caller, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate_per_s)
            if tokens >= 1.0:
                self._buckets[caller] = (tokens - 1.0, now)
                ok = True
            else:
                self._buckets[caller] = (tokens, now)
                ok = False
            while len(self._buckets) > self._max:
                self._buckets.popitem(last=False)
        if not ok:
            wait_s = (1.0 - tokens) / self.rate_per_s
            retry = max(1, math.ceil(wait_s))
            raise RateLimitedError(
                f"rate limit of {self.rate_per_s:g} requests/s (burst {self.burst:g}) exceeded; "
                f"retry after {retry} s",
                retry_after_s=retry,
            )
