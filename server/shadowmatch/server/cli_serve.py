"""``shadowmatch serve ARCHIVE… [--host] [--port] [--workers N] [--server uvicorn|granian]``: run the API.

The ASGI server is uvicorn by default; ``--server granian`` (if the ``granian`` package is installed) runs
the same app on granian's Rust HTTP stack, about twice uvicorn's rate for tile GETs.

Options default to the ``SHADOWMATCH_*`` settings (``SHADOWMATCH_ARCHIVES``, ``SHADOWMATCH_HOST``,
``SHADOWMATCH_PORT``, ``SHADOWMATCH_WORKERS``), so a container can run ``shadowmatch serve`` with its
configuration in the environment. With ``--workers N > 1`` uvicorn starts N processes, each building
its app from the environment (``shadowmatch.server.app:app_from_env``, a factory): the command line's
choices are passed on as ``SHADOWMATCH_*`` variables. granian always works that way.

This module imports FastAPI and uvicorn only inside the handler.
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve",
        help="serve archives over HTTP (tiles, TileJSON, /v1/match)",
        description="Serve skymask archives over HTTP. ARCHIVE is a path (dataset id = file stem), id=path, a "
        "folder (every *.pmtiles in it) or a URL; without any, SHADOWMATCH_ARCHIVES is used. A replaced or added "
        "archive is picked up without a restart (SIGHUP, and a look at the files every --reload-interval-s). "
        "Other settings: SHADOWMATCH_* variables (docs/api.md).",
    )
    p.add_argument("archives", nargs="*", metavar="ARCHIVE", help="archive path or id=path")
    p.add_argument("--host", default=None, help="address to bind (default $SHADOWMATCH_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default $SHADOWMATCH_PORT or 8000)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default $SHADOWMATCH_WORKERS or 1)")
    p.add_argument("--api-key-file", default=None,
                   help="file with one accepted API key per line (else $SHADOWMATCH_API_KEYS; none: no auth)")
    p.add_argument("--verify", choices=["startup", "lazy", "off"], default=None,
                   help="verify every tile's checksum at start-up (default), on the first /readyz, or never")
    p.add_argument("--log-format", choices=["text", "json"], default=None,
                   help="the server's log lines: one JSON object each (the default for serve, as a service's logs "
                   "are read by machines; $SHADOWMATCH_LOG_FORMAT) or text. The other commands default to text")
    p.add_argument("--no-access-log", action="store_true", help="no log line per request")
    p.add_argument("--server", choices=["uvicorn", "granian"], default=None,
                   help="ASGI server (default $SHADOWMATCH_SERVER or uvicorn; granian needs the granian package)")
    p.add_argument("--nav", action="append", default=None, metavar="PATH",
                   help="RINEX navigation file or directory (watched for new daily files) for raw measurements; "
                   "repeatable (default $SHADOWMATCH_NAV)")
    p.add_argument("--reload-interval-s", type=float, default=None,
                   help="look for replaced or added archives every this many seconds (default 2; 0: on SIGHUP only)")
    p.add_argument("--basemap", default=None, metavar="URL",
                   help="the viewer's basemap: a MapLibre style URL (*.json), a raster tile URL ({z}/{x}/{y}) or "
                   "a PMTiles archive URL (default $SHADOWMATCH_BASEMAP; none: nothing from a CDN)")
    p.add_argument("--proxy-headers", action="store_true",
                   help="trust X-Forwarded-For/Proto from $FORWARDED_ALLOW_IPS (behind a load balancer)")
    p.set_defaults(handler=_serve)


def _serve(args: argparse.Namespace) -> int:
    import logging

    from shadowmatch.core.errors import InputError
    from shadowmatch.core.logs import configure_logging
    from shadowmatch.server.settings import Settings

    overrides: dict[str, Any] = {}
    if args.archives:
        overrides["archives"] = list(args.archives)
    for name in ("host", "port", "workers", "verify", "log_format", "server", "basemap", "reload_interval_s"):  # options given: Settings fields
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.no_access_log:
        overrides["access_log"] = False
    if args.nav:
        overrides["nav"] = list(args.nav)
    if args.api_key_file:
        try:
            with open(args.api_key_file, encoding="utf-8") as f:
                overrides["api_keys"] = [ln.strip() for ln in f if ln.strip() and not ln.startswith("#")]
        except OSError as exc:
            raise InputError(f"cannot read --api-key-file {args.api_key_file}: {exc.strerror}") from None
    from pydantic import ValidationError

    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise InputError("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors())) from None
    if not settings.archives:
        raise InputError("no archives to serve: give ARCHIVE paths or set SHADOWMATCH_ARCHIVES")
    for spec in settings.archive_specs():
        if not spec.is_url and not (spec.path.is_file() or spec.path.is_dir()):
            raise InputError(f"archive {spec.path} (dataset {spec.id!r}) does not exist (give a .pmtiles file, "
                             "a folder of them, or a URL)")
    for nav in settings.nav:
        if not os.path.exists(nav):
            raise InputError(f"--nav {nav}: no such file or directory")

    configure_logging(level=logging.INFO, as_json=settings.log_format == "json")
    env = {
        "SHADOWMATCH_ARCHIVES": json.dumps(settings.archives),
        "SHADOWMATCH_VERIFY": settings.verify,
        "SHADOWMATCH_LOG_FORMAT": settings.log_format,
        "SHADOWMATCH_ACCESS_LOG": "true" if settings.access_log else "false",
        "SHADOWMATCH_READ_TIMEOUT_S": repr(settings.read_timeout_s),
        "SHADOWMATCH_NAV": json.dumps(settings.nav),
        "SHADOWMATCH_RELOAD_INTERVAL_S": repr(settings.reload_interval_s),
    }
    if settings.basemap:
        env["SHADOWMATCH_BASEMAP"] = settings.basemap
    if "api_keys" in overrides:
        env["SHADOWMATCH_API_KEYS"] = json.dumps(overrides["api_keys"])
    if settings.server == "granian":
        try:
            from granian import Granian
            from granian.constants import Interfaces
        except ImportError:
            raise InputError("--server granian needs the granian package (pip install granian)") from None
        if args.proxy_headers:
            logging.getLogger("shadowmatch.server").warning("--proxy-headers is a uvicorn option; granian ignores it")
        os.environ.update(env)  # each granian worker builds its app from the environment
        from granian.http import HTTP1Settings

        Granian(
            "shadowmatch.server.app:app_from_env", address=settings.host, port=settings.port,
            interface=Interfaces.ASGI, workers=settings.workers, factory=True, log_enabled=False,
            log_access=False, workers_kill_timeout=10,
            http1_settings=HTTP1Settings(header_read_timeout=max(1, round(settings.read_timeout_s * 1000))),
        ).serve()
        return 0

    import uvicorn

    common: dict[str, Any] = {
        "host": settings.host,
        "port": settings.port,
        "log_config": None,  # keep our logging set-up
        "access_log": False,  # we log each request ourselves, with its request id
        "proxy_headers": bool(args.proxy_headers),
        "server_header": False,
        "timeout_graceful_shutdown": 10,
    }
    if settings.workers > 1:
        # each worker process builds its own app from the environment
        os.environ.update(env)
        uvicorn.run("shadowmatch.server.app:app_from_env", factory=True, workers=settings.workers, **common)
    else:
        from shadowmatch.server.app import create_app

        uvicorn.run(create_app(settings.app()), **common)
    return 0
