"""The app factory: ``create_app(settings) -> FastAPI`` (titiler style), and ``app_from_env`` for uvicorn.

::

    from shadowmatch.server import AppSettings, create_app
    app = create_app(AppSettings(archives=["hk=/data/hk.pmtiles"]))

    uvicorn --factory shadowmatch.server.app:app_from_env    # settings from SHADOWMATCH_* variables

Archives are opened (memory-mapped) when the app is made, and verified then unless
``verify='lazy'`` (first ``/readyz``) or ``'off'``. Middleware, outermost first: request context
(request id, access log, request metrics), the HTTP conventions (HEAD, ``RateLimit-*``, ``Vary``:
:mod:`shadowmatch.server.conventions`), CORS (for the configured origins; without any, GET and HEAD from
every origin), the tile fast path
(:mod:`shadowmatch.server.fastpath`), gzip for JSON answers, the body-size limit. The viewer (``/``) and
``/docs`` are served from built static files (:mod:`shadowmatch.server.routes_viewer`).
Tile payloads are never compressed by the server: they are compressed already and go out as stored.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from anyio import CapacityLimiter
from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from shadowmatch.core.wire import (
    API_KEY_HEADER,
    ETAG_HEADER,
    IF_NONE_MATCH_HEADER,
    RATELIMIT_HEADERS,
    REQUEST_ID_HEADER,
    RETRY_AFTER_HEADER,
    TILE_PATH,
)
from shadowmatch.server.conventions import HttpConventions, JsonGzip
from shadowmatch.server.datasets import ArchiveWatcher, DatasetRegistry
from shadowmatch.server.errors import install_exception_handlers
from shadowmatch.server.fastpath import TileFastPath
from shadowmatch.server.metrics import Metrics
from shadowmatch.server.middleware import (
    ASGIApp,
    BodyLimitMiddleware,
    PublicReadCors,
    Receive,
    RequestContextMiddleware,
    Scope,
    Send,
)
from shadowmatch.server.navstore import NavStore
from shadowmatch.server.openapi import DESCRIPTION, custom_openapi
from shadowmatch.server.security import KeyChecker, make_limiter
from shadowmatch.server.settings import AppSettings, LaunchSettings
from shadowmatch.server.state import ServerState
from shadowmatch.server.tileanswer import TileAnswers

__all__ = ["ShadowMatchAPI", "app_from_env", "create_app"]

log = logging.getLogger("shadowmatch.server")

API_VERSION = "1.0.0"


class ShadowMatchAPI(FastAPI):
    """FastAPI with shadowmatch's pure ASGI middleware chain (``front``) in front of Starlette's own stack.

    ``front`` (request context → HTTP conventions → CORS → tile fast path → JSON gzip → body limit) ends in
    :meth:`asgi_core`, the plain FastAPI app (error middleware, exception handlers, routing). The request context
    first asks the fast path's quick answer (a plain tile GET), which skips the layers in between.
    """

    front: ASGIApp | None = None

    async def asgi_core(self, scope: Scope, receive: Receive, send: Send) -> None:
        await super().__call__(scope, receive, send)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.front is None:
            await super().__call__(scope, receive, send)
        else:
            await self.front(scope, receive, send)


def _on_sighup(datasets: DatasetRegistry) -> Callable[[], None] | None:
    """Reload the archives on SIGHUP (in a thread: verifying a replaced archive takes a while). Only where the
    event loop runs in the main thread (uvicorn, granian's workers); returns the function that removes it."""
    import asyncio
    import signal
    import threading

    if not hasattr(signal, "SIGHUP") or threading.current_thread() is not threading.main_thread():
        return None
    loop = asyncio.get_running_loop()

    def on_hup() -> None:
        log.info("SIGHUP: reloading the archives")
        loop.run_in_executor(None, datasets.reload)

    try:
        loop.add_signal_handler(signal.SIGHUP, on_hup)
    except (NotImplementedError, RuntimeError, ValueError):
        return None
    return lambda: loop.remove_signal_handler(signal.SIGHUP)


def create_app(settings: AppSettings | None = None) -> FastAPI:
    """A configured app. Opens (and, by default, verifies) every archive in ``settings.archives``. ``settings``:
    the app's settings (an :class:`AppSettings`, or a whole :class:`~shadowmatch.server.settings.Settings`);
    default: from the ``SHADOWMATCH_*`` variables."""
    settings = settings if settings is not None else AppSettings()
    datasets = DatasetRegistry(settings.archive_specs(), cache_tiles=settings.cache_tiles, settings=settings)
    if settings.verify == "startup":
        for ds in datasets:
            ds.verify()
    metrics = Metrics(datasets.readers, reloads=lambda: datasets.reloads)
    state = ServerState(
        settings=settings,
        datasets=datasets,
        metrics=metrics,
        keys=KeyChecker(settings.key_bytes()),
        limiter=make_limiter(settings.rate_limit_per_s, settings.rate_limit_burst, settings.rate_limit_storage),
        match_limiter=CapacityLimiter(settings.match_threads),
    )

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        datasets.reopen()  # a no-op the first time; after a shutdown, the archives it closed
        log.info("serving %d datasets: %s", len(datasets), ", ".join(datasets.ids()) or "none")
        watcher = ArchiveWatcher(datasets, settings.reload_interval_s).start()
        hup = _on_sighup(datasets)
        try:
            yield
        finally:
            if hup is not None:
                hup()
            watcher.stop()
            datasets.close()

    app = ShadowMatchAPI(
        title="shadowmatch",
        version=API_VERSION,
        description=DESCRIPTION,
        lifespan=lifespan,
        docs_url=None,  # /docs: Swagger UI from the built static files (routes_viewer), no CDN
        redoc_url=None,
    )
    app.state.shadowmatch = state
    tiles = TileAnswers(datasets, metrics, max_age_s=settings.tile_max_age_s)  # the route's and the fast path's
    app.state.tiles = tiles
    app.state.navstore = NavStore(settings.nav, rescan_s=settings.nav_rescan_s, max_files=settings.nav_max_files)
    install_exception_handlers(app)

    from shadowmatch.server import routes_datasets, routes_health, routes_match, routes_nav, routes_viewer

    app.include_router(routes_datasets.router)
    app.include_router(routes_match.router)
    app.include_router(routes_nav.router)
    app.include_router(routes_health.router)
    routes_viewer.install_viewer(app, routes_viewer.static_dir(settings.static_dir),
                                 config=routes_viewer.viewer_config(settings))
    app.openapi = custom_openapi(  # type: ignore[method-assign]
        app, auth_enabled=state.keys.enabled, rate_limited=state.limiter.enabled)

    # Our middleware runs in front of Starlette's stack (see ShadowMatchAPI), so a tile GET answered by
    # the fast path skips FastAPI's layers entirely.
    front: ASGIApp = JsonGzip(BodyLimitMiddleware(app.asgi_core, max_body_bytes=settings.max_body_bytes,
                                                  read_timeout_s=settings.read_timeout_s))
    fast = TileFastPath(front, state=state, tiles=tiles) if settings.tile_fast_path else None
    if fast is not None:
        front = fast
    if settings.cors_origins:
        front = CORSMiddleware(
            front,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "HEAD", "POST", "OPTIONS"],
            allow_headers=["Content-Type", IF_NONE_MATCH_HEADER, API_KEY_HEADER, REQUEST_ID_HEADER],
            expose_headers=[ETAG_HEADER, "Cache-Control", RETRY_AFTER_HEADER, REQUEST_ID_HEADER, *RATELIMIT_HEADERS],
            max_age=600,
        )
    elif settings.cors_public_reads:
        front = PublicReadCors(
            front, allow_headers=[IF_NONE_MATCH_HEADER, API_KEY_HEADER, REQUEST_ID_HEADER],
            expose_headers=[ETAG_HEADER, "Cache-Control", RETRY_AFTER_HEADER, REQUEST_ID_HEADER, *RATELIMIT_HEADERS])
    front = HttpConventions(front, keys_enabled=state.keys.enabled, rate_limited=state.limiter.enabled)
    ctx = RequestContextMiddleware(front, metrics=metrics, access_log_enabled=settings.access_log,
                                   quick=fast.quick if fast is not None else None, quick_route=TILE_PATH)
    app.front = ctx
    return app


def app_from_env() -> FastAPI:
    """Factory for ``uvicorn --factory``: settings from ``SHADOWMATCH_*``, logging configured from them."""
    from shadowmatch.core.logs import configure_logging

    configure_logging(level=logging.INFO, as_json=LaunchSettings().log_format == "json")
    return create_app(AppSettings())
