"""shadowmatch's HTTP service: skymask tiles for devices and matching on the server (FastAPI).

Modules: ``app`` (``create_app(settings)``, ``app_from_env``), ``settings`` (``SHADOWMATCH_*``), ``errors``
(the one exception→status map), ``routes_datasets``, ``routes_match``, ``routes_health``, ``security``
(API keys, rate limit), ``metrics`` (Prometheus), ``middleware`` and ``fastpath`` (pure ASGI),
``datasets`` (the served archives), ``cli_serve`` (``shadowmatch serve``). The API: ``docs/api.md``.
Nothing here is imported by the core or the client.
"""
