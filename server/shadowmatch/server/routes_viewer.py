"""The web viewer at ``/`` and the API docs at ``/docs``, from built static files (no CDN).

``js/viewer/build.mjs`` (``npm ci --prefix js && npm run build --prefix js``) bundles the viewer (MapLibre GL
JS, the ``pmtiles`` library and the JS tile decoder) and copies the Swagger UI assets into the *static
folder*: ``SHADOWMATCH_STATIC_DIR``, else the package's own ``static/``. The package's folder is committed
(CI checks that a fresh build gives the same bytes), so a checkout and the server's wheel serve the viewer
without Node.js::

    static/viewer/index.html, viewer.js, viewer.css, maplibre-gl-worker.mjs
    static/docs/swagger-ui-bundle.js, swagger-ui.css, favicon-32x32.png
    static/build.json                      (package versions and file hashes of the build)

They are served under ``/static/``, and ``/viewer.json`` tells the viewer its configuration (the basemap:
``SHADOWMATCH_BASEMAP``, none by default). When a part is missing, ``/`` (or ``/docs``) answers 404 with a page (or,
for a client that does not ask for HTML, the usual JSON error) saying how to build it; the API itself
works without them. These routes need no API key (they hold no data; the viewer sends the key the user
types to ``/v1``).
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope

from shadowmatch.server.errors import error_response

__all__ = ["BUILD_COMMAND", "DEFAULT_STATIC_DIR", "install_viewer", "static_dir", "viewer_config"]

DEFAULT_STATIC_DIR = Path(__file__).resolve().parent / "static"
BUILD_COMMAND = "npm ci --prefix js && npm run build --prefix js"
"""Run from the repository root (Node.js ≥ 18); writes ``DEFAULT_STATIC_DIR`` (committed: only needed after a
change to ``js/``, or for a ``SHADOWMATCH_STATIC_DIR`` of one's own)."""
VIEWER_FILES = ("viewer/index.html", "viewer/viewer.js", "viewer/viewer.css", "viewer/maplibre-gl-worker.mjs")
DOCS_FILES = ("docs/swagger-ui-bundle.js", "docs/swagger-ui.css", "docs/favicon-32x32.png")


def static_dir(configured: Path | None) -> Path:
    """The static folder: the configured one, else the package's ``static/``."""
    return Path(configured) if configured is not None else DEFAULT_STATIC_DIR


def viewer_config(settings: Any) -> dict[str, Any]:
    """What ``/viewer.json`` tells the viewer: the basemap and its attribution (None: a plain background)."""
    return {"basemap": settings.basemap, "basemap_attribution": settings.basemap_attribution}


def _missing(folder: Path, files: tuple[str, ...]) -> list[str]:
    return [f for f in files if not (folder / f).is_file()]


def _not_built(request: Request, what: str, folder: Path, missing: list[str]) -> Response:
    message = (
        f"the {what} is not built: {', '.join(missing)} missing in {folder}. Build it from the repository root "
        f"with `{BUILD_COMMAND}` (Node.js ≥ 18; or set SHADOWMATCH_STATIC_DIR to a built folder), then restart "
        "the server. The API works without it: /v1/datasets, /openapi.json."
    )
    if "text/html" not in request.headers.get("accept", ""):
        return error_response(404, "not_found", message)
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>shadowmatch: {html.escape(what)} not built</title></head>
<body style="font-family: sans-serif; max-width: 44em; margin: 3em auto; line-height: 1.5">
<h1>shadowmatch: the {html.escape(what)} is not built</h1>
<p>These files are missing in <code>{html.escape(str(folder))}</code>: {html.escape(", ".join(missing))}.</p>
<p>Build them from the repository root (Node.js ≥ 18 and npm):</p>
<pre>{html.escape(BUILD_COMMAND)}</pre>
<p>then restart <code>shadowmatch serve</code> (or point <code>SHADOWMATCH_STATIC_DIR</code> at a built folder).</p>
<p>The API works without them: <a href="v1/datasets">/v1/datasets</a>, <a href="openapi.json">/openapi.json</a>.</p>
</body></html>
"""
    return HTMLResponse(page, status_code=404)


def install_viewer(app: FastAPI, folder: Path, config: dict[str, Any] | None = None) -> None:
    """Add ``/``, ``/viewer.json``, ``/docs`` and ``/static/`` to ``app``, serving the built files in ``folder``."""
    viewer_json = dict(config or {"basemap": None, "basemap_attribution": None})

    @app.get("/viewer.json", include_in_schema=False)
    async def viewer_settings() -> Response:
        return JSONResponse(viewer_json, headers={"Cache-Control": "no-cache"})

    @app.get("/", include_in_schema=False)
    async def viewer(request: Request) -> Response:
        missing = _missing(folder, VIEWER_FILES)
        if missing:
            return _not_built(request, "viewer", folder, missing)
        return FileResponse(folder / "viewer" / "index.html", media_type="text/html",
                            headers={"Cache-Control": "no-cache"})

    @app.get("/docs", include_in_schema=False)
    async def docs(request: Request) -> Response:
        missing = _missing(folder, DOCS_FILES)
        if missing:
            return _not_built(request, "API documentation (Swagger UI)", folder, missing)
        return get_swagger_ui_html(
            openapi_url="openapi.json",
            title=f"{app.title} API",
            swagger_js_url="static/docs/swagger-ui-bundle.js",
            swagger_css_url="static/docs/swagger-ui.css",
            swagger_favicon_url="static/docs/favicon-32x32.png",
            swagger_ui_parameters={"validatorUrl": None},  # no calls to the public validator
        )

    # check_dir=False: the app starts without a build; a missing file is a 404 then.
    app.mount("/static", _Static(directory=folder, check_dir=False), name="static")


class _Static(StaticFiles):
    """StaticFiles that starts without its folder (a 404 then, not StaticFiles' RuntimeError and a 500)."""

    async def check_config(self) -> None:
        if Path(self.directory or "").is_dir():
            await super().check_config()

    async def get_response(self, path: str, scope: Scope) -> Response:
        if not Path(self.directory or "").is_dir():
            return error_response(404, "not_found", f"no static file {path!r}: the static folder is not built "
                                  f"(`{BUILD_COMMAND}`)")
        return await super().get_response(path, scope)
