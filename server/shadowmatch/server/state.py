"""What the routes share: settings, datasets, metrics, security, the matching thread limiter."""

from __future__ import annotations

from dataclasses import dataclass

from anyio import CapacityLimiter
from fastapi import Request, Security
from fastapi.security import APIKeyHeader

from shadowmatch.server.datasets import DatasetRegistry
from shadowmatch.server.errors import RateLimitedError
from shadowmatch.server.metrics import Metrics
from shadowmatch.server.security import API_KEY_HEADER, KeyChecker, RateLimiter
from shadowmatch.server.settings import AppSettings

__all__ = ["RATE_CHECKED", "RATE_STATE", "ServerState", "get_state", "guard"]

RATE_CHECKED = "shadowmatch.rate_checked"
"""Scope key set when a request's rate-limit token was already taken (by the tile fast path)."""
RATE_STATE = "shadowmatch.rate_state"
"""Scope key of the caller's quota after this request (:class:`~shadowmatch.server.security.RateState`),
which :class:`~shadowmatch.server.conventions.HttpConventions` turns into ``RateLimit-*`` headers."""


@dataclass
class ServerState:
    settings: AppSettings
    datasets: DatasetRegistry
    metrics: Metrics
    keys: KeyChecker
    limiter: RateLimiter
    match_limiter: CapacityLimiter


async def get_state(request: Request) -> ServerState:
    """The app's :class:`ServerState` (set by ``create_app``). Async on purpose: FastAPI runs a sync
    dependency in the thread pool, which would cost two thread hops per request."""
    st: ServerState = request.app.state.shadowmatch
    return st


_api_key = APIKeyHeader(
    name=API_KEY_HEADER,
    auto_error=False,
    description="API key, when the server is configured with keys (401 without one, 403 for a wrong one)",
)


async def guard(request: Request, api_key: str | None = Security(_api_key)) -> None:
    """Router dependency of every /v1 route: API key check, then the per-key rate limit."""
    st: ServerState = request.app.state.shadowmatch
    # every field line, as the tile fast path reads them (``api_key`` above is only the first: it declares
    # the security scheme in the OpenAPI schema)
    label = st.keys.check_all(request.headers.getlist(API_KEY_HEADER))
    if st.limiter.enabled and not request.scope.get(RATE_CHECKED):
        caller = label or (request.client.host if request.client else "unknown")
        try:
            request.scope[RATE_STATE] = st.limiter.take(caller)
        except RateLimitedError as exc:
            request.scope[RATE_STATE] = exc.state
            st.metrics.rate_limited.inc()
            raise
