"""Optional API keys (``X-API-Key``) and a per-key rate limit: in this process, or shared by replicas.

Keys are compared with :func:`hmac.compare_digest` against every configured key (no early exit, so
the time taken does not depend on which key matched), and are never logged: the rate limiter and the
logs only see a key's index (``key0``, ``key1``, …). Without configured keys, authentication is off
and the rate limit is kept per client address.

Two limiters with one interface (``enabled``, ``take(caller) -> RateState``):

* :class:`TokenBucketLimiter` (the default): token buckets in this process's memory.
* :class:`SharedLimiter` (``SHADOWMATCH_RATE_LIMIT_STORAGE=redis://…``, ``memcached://…``, ``memory://``):
  the ``limits`` package's sliding-window counter in a storage every replica reaches, so N replicas
  give a key one limit, not N. Same settings: ``burst`` requests per window of ``⌈burst / rate⌉`` s.

Both describe the caller's quota after each request in a :class:`RateState`, which the responses carry
as ``RateLimit-Limit``, ``RateLimit-Remaining``, ``RateLimit-Reset`` and ``RateLimit-Policy``
(draft-ietf-httpapi-ratelimit-headers, the separate-field form) beside ``Retry-After`` on a 429.
"""

from __future__ import annotations

import hmac
import logging
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from shadowmatch.core.wire import API_KEY_HEADER, RATELIMIT_HEADERS
from shadowmatch.server.errors import AuthInvalidError, AuthMissingError, RateLimitedError

__all__ = [
    "API_KEY_HEADER",
    "KeyChecker",
    "RateLimiter",
    "RateState",
    "SharedLimiter",
    "TokenBucketLimiter",
    "make_limiter",
]

log = logging.getLogger("shadowmatch.server")

_RATELIMIT_NAMES = tuple(h.lower().encode() for h in RATELIMIT_HEADERS)


@dataclass(frozen=True, slots=True)
class RateState:
    """A caller's quota after a request: what the ``RateLimit-*`` response headers say."""

    limit: int
    """requests a full quota holds (the burst)"""
    remaining: int
    """requests left now"""
    reset_s: int
    """seconds until ``remaining`` grows again (0: the quota is full)"""
    window_s: int
    """the policy's window [s]: a full quota is refilled in this time"""

    def headers(self) -> list[tuple[bytes, bytes]]:
        """The ``RateLimit-*`` header fields, as ASGI header pairs."""
        values = (str(self.limit), str(self.remaining), str(self.reset_s), f"{self.limit};w={self.window_s}")
        return [(name, v.encode()) for name, v in zip(_RATELIMIT_NAMES, values, strict=True)]


class RateLimiter(Protocol):
    """What the routes and the fast path need of a limiter."""

    @property
    def enabled(self) -> bool: ...

    def take(self, caller: str) -> RateState | None:
        """Spend one request of ``caller``: its quota after it (None when disabled); raises
        :class:`RateLimitedError` (with ``state``) when the quota is spent."""
        ...


def _window_s(rate_per_s: float, burst: float) -> int:
    return max(1, math.ceil(burst / rate_per_s)) if rate_per_s > 0 else 0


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

    def take(self, caller: str) -> RateState | None:
        """Spend one token of ``caller``: the bucket after it; raises :class:`RateLimitedError` with
        ``Retry-After`` when empty."""
        if not self.enabled:
            return None
        now = self._clock()  # type: ignore[operator]
        with self._lock:
            tokens, last = self._buckets.pop(caller, (self.burst, now))
            tokens = min(self.burst, tokens + (now - last) * self.rate_per_s)
            if tokens >= 1.0:
                tokens -= 1.0
                ok = True
            else:
                ok = False
            self._buckets[caller] = (tokens, now)
            while len(self._buckets) > self._max:
                self._buckets.popitem(last=False)
        # seconds until the next whole token (0 when the bucket is full)
        wait_s = 0.0 if tokens >= self.burst else (math.floor(tokens) + 1.0 - tokens) / self.rate_per_s
        reset = max(1, math.ceil(wait_s - 1e-9)) if wait_s > 0 else 0
        state = RateState(int(self.burst), math.floor(tokens), reset, _window_s(self.rate_per_s, self.burst))
        if not ok:
            raise RateLimitedError(
                f"rate limit of {self.rate_per_s:g} requests/s (burst {self.burst:g}) exceeded; "
                f"retry after {reset} s",
                retry_after_s=reset,
                state=state,
            )
        return state


class SharedLimiter:
    """The rate limit kept in a storage that several server processes share (``limits`` package).

    ``storage_uri``: any ``limits`` storage URI — ``redis://host:6379/0``, ``redis+sentinel://…``,
    ``memcached://host:11211``, ``memory://`` (this process only; for tests). A quota of ``burst``
    requests per window of ``⌈burst / rate_per_s⌉`` seconds, counted with the sliding-window counter
    (the previous window's count weighted by its overlap, plus the current one's). When the storage
    cannot be reached the request is let through (fail open) and a warning is logged (at most once a
    minute): a broken Redis must not take the API down.
    """

    def __init__(self, rate_per_s: float, burst: int, storage_uri: str, *, namespace: str = "shadowmatch") -> None:
        try:
            from limits import RateLimitItemPerSecond
            from limits.storage import storage_from_string
            from limits.strategies import SlidingWindowCounterRateLimiter
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ImportError(
                f"SHADOWMATCH_RATE_LIMIT_STORAGE needs the limits package ({exc}); install "
                "'shadowmatch-server[redis]' or 'shadowmatch-server[memcached]'",
                name=exc.name,
            ) from exc
        self.rate_per_s = float(rate_per_s)
        self.burst = max(1, int(burst))
        self.window_s = _window_s(self.rate_per_s, self.burst)
        self.storage_uri = storage_uri
        try:
            self._storage: Any = storage_from_string(storage_uri)
        except Exception as exc:  # limits' ConfigurationError, a ValueError for a bad port, a driver's own
            from shadowmatch.core.errors import InputError
            from shadowmatch.server.redact import scrub

            raise InputError(f"SHADOWMATCH_RATE_LIMIT_STORAGE={scrub(storage_uri)!r} is not a storage the limits "
                             f"package can use ({scrub(str(exc), storage_uri)}); use e.g. redis://host:6379, "
                             "memcached://host:11211 or memory://") from None
        self._strategy = SlidingWindowCounterRateLimiter(self._storage)
        self._item = RateLimitItemPerSecond(self.burst, max(1, self.window_s), namespace=namespace)
        self._warned_at = -math.inf

    @property
    def enabled(self) -> bool:
        return self.rate_per_s > 0

    def take(self, caller: str) -> RateState | None:
        if not self.enabled:
            return None
        try:
            ok = self._strategy.hit(self._item, caller)
            stats = self._strategy.get_window_stats(self._item, caller)
        except Exception as exc:  # the storage is down: let the request through, say so now and then
            now = time.monotonic()
            if now - self._warned_at > 60.0:
                self._warned_at = now
                log.warning("rate-limit storage %s not reachable (%s); requests are not limited",
                            self._storage.__class__.__name__, exc)
            return None
        reset_in = max(0.0, stats.reset_time - time.time())
        remaining = int(stats.remaining)
        reset = 0 if remaining >= self.burst else max(1, math.ceil(reset_in))
        state = RateState(self.burst, remaining, reset, self.window_s)
        if not ok:
            raise RateLimitedError(
                f"rate limit of {self.burst} requests per {self.window_s} s exceeded; retry after {reset} s",
                retry_after_s=reset,
                state=state,
            )
        return state


def make_limiter(rate_per_s: float, burst: int, storage_uri: str | None) -> TokenBucketLimiter | SharedLimiter:
    """The limiter the settings ask for: token buckets in this process, or a shared one."""
    if storage_uri and rate_per_s > 0:
        return SharedLimiter(rate_per_s, burst, storage_uri)
    return TokenBucketLimiter(rate_per_s, burst)
