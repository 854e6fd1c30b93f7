"""shadowmatch's HTTP service: skymask tiles for devices and matching on the server (FastAPI).

::

    from shadowmatch.server import AppSettings, create_app
    app = create_app(AppSettings(archives=["hk=/data/hk.pmtiles"]))

The public names: :func:`create_app` (the app factory), :class:`AppSettings` (what the app is configured with),
:class:`LaunchSettings` (how ``shadowmatch serve`` runs it), :class:`Settings` (both; ``SHADOWMATCH_*``
variables). They are imported on first use, so that ``shadowmatch`` commands other than ``serve`` do not
import FastAPI.

Modules: ``app`` (``create_app``, ``app_from_env``), ``settings``, ``errors`` (the one exception→status map),
``routes_datasets``, ``routes_match``, ``routes_health``, ``security`` (API keys, rate limit), ``metrics``
(Prometheus), ``tileanswer`` (the one tile answer), ``middleware``, ``conventions`` and ``fastpath`` (pure
ASGI), ``datasets`` (the served archives), ``cli_serve`` (``shadowmatch serve``). The API: ``docs/api.md``.
Nothing here is imported by the core or the client.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.server.app import create_app
    from shadowmatch.server.settings import AppSettings, LaunchSettings, Settings

__all__ = ["AppSettings", "LaunchSettings", "Settings", "create_app"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name == "create_app":
        from shadowmatch.server import app

        return app.create_app
    if name in ("AppSettings", "LaunchSettings", "Settings"):
        from shadowmatch.server import settings

        return getattr(settings, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
