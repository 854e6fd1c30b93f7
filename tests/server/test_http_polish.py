"""The HTTP details a map client and an operator expect (issue: HTTP polish):

CORS for GET/HEAD from any origin by default (and none for POST), RFC 9457 problem details on every error,
process / Python / build-info series on /metrics (prometheus_client's collectors), JSON logs without uvicorn's
``color_message`` or terminal escapes, TileJSON without an empty ``attribution``, ``/viewer.json``.
"""

from __future__ import annotations

import io
import json
import logging
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from shadowmatch.core.logs import JsonFormatter
from shadowmatch.server.app import create_app
from shadowmatch.server.settings import Settings


def _client(archive: Path, **kw: Any) -> TestClient:
    return TestClient(create_app(Settings(archives=[f"street={archive}"], access_log=False, **kw)))


def test_cors_reads_from_any_origin_by_default(archive_path: Path) -> None:
    c = _client(archive_path)
    r = c.get("/v1/datasets", headers={"Origin": "https://maps.example.org"})
    assert r.status_code == 200 and r.headers["access-control-allow-origin"] == "*"
    assert "ETag" in r.headers["access-control-expose-headers"]
    tj = c.get("/v1/datasets/street").json()
    tile = tj["tiles"][0].split("/v1/", 1)[1]
    r = c.get(f"/v1/{tile.format(z=19, x=0, y=0)}", headers={"Origin": "https://maps.example.org"})
    assert r.headers.get("access-control-allow-origin") == "*"  # a 404 too: readable, so the page sees why
    pre = c.options("/v1/datasets/street", headers={"Origin": "https://a.org", "Access-Control-Request-Method": "GET",
                                                    "Access-Control-Request-Headers": "x-api-key"})
    assert pre.status_code == 204 and pre.headers["access-control-allow-methods"] == "GET, HEAD"
    assert "X-API-Key" in pre.headers["access-control-allow-headers"]
    # POST gets no CORS headers by default (matching from a page of another origin needs CORS_ORIGINS)
    r = c.post("/v1/match", json={}, headers={"Origin": "https://a.org"})
    assert "access-control-allow-origin" not in r.headers
    pre = c.options("/v1/match", headers={"Origin": "https://a.org", "Access-Control-Request-Method": "POST"})
    assert "access-control-allow-origin" not in pre.headers
    off = _client(archive_path, cors_public_reads=False)
    assert "access-control-allow-origin" not in off.get("/v1/datasets", headers={"Origin": "https://a.org"}).headers


def test_errors_are_problem_details(archive_path: Path) -> None:
    c = _client(archive_path)
    r = c.get("/v1/datasets/nope")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    body = r.json()
    assert body["type"] == "urn:shadowmatch:problem:not_found" and body["title"] == "Not Found"
    assert body["status"] == 404 and body["instance"] == "/v1/datasets/nope"
    assert isinstance(body["detail"], str) and body["detail"] == body["message"] and body["request_id"]
    r = c.get("/v1/datasets/street/tiles?bbox=1,2")
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["errors"][0]["field"] == "query.bbox" and isinstance(r.json()["detail"], str)
    spec = c.get("/openapi.json").json()
    resp = spec["paths"]["/v1/datasets/{dataset}"]["get"]["responses"]["404"]["content"]
    assert set(resp) == {"application/problem+json"} and "schema" in resp["application/problem+json"]


def test_metrics_have_process_python_and_build_info(archive_path: Path) -> None:
    text = _client(archive_path).get("/metrics").text
    for series in ("process_resident_memory_bytes", "process_cpu_seconds_total", "process_open_fds",
                   "python_info{", "python_gc_objects_collected_total", "shadowmatch_build_info{"):
        assert series in text, series
    line = next(x for x in text.splitlines() if x.startswith("shadowmatch_build_info{"))
    assert 'version="0.1.0"' in line and 'python="3.' in line


def test_json_logs_carry_no_color_message() -> None:
    rec = logging.LogRecord("uvicorn.error", logging.INFO, __file__, 0, "Uvicorn running on %s", ("\x1b[1mhttp://x\x1b[0m",),
                            None)
    rec.color_message = "Uvicorn running on \x1b[1m%s\x1b[0m"
    out = json.loads(JsonFormatter().format(rec))
    assert "color_message" not in out and out["msg"] == "Uvicorn running on http://x" and "\x1b" not in json.dumps(out)


def test_tilejson_leaves_an_empty_attribution_out(archive_path: Path) -> None:
    """``shadowmatch build`` without --attribution stores ""; TileJSON then has no attribution (docs/api.md)."""
    from types import SimpleNamespace

    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.server.routes_datasets import tilejson

    with ArchiveReader(archive_path) as r:
        meta = dict(r.metadata)
        for empty in ("", None):
            meta["attribution"] = empty
            ds = SimpleNamespace(id="street", metadata=meta, build_id="b1", reader=r)
            assert tilejson(ds, "http://x").attribution is None  # type: ignore[arg-type]
    assert "attribution" in _client(archive_path).get("/v1/datasets/street").json()  # a real one is kept


def test_viewer_config(archive_path: Path) -> None:
    assert _client(archive_path).get("/viewer.json").json() == {"basemap": None, "basemap_attribution": None}
    c = _client(archive_path, basemap="https://tiles.example.org/{z}/{x}/{y}.png", basemap_attribution="© x")
    assert c.get("/viewer.json").json() == {"basemap": "https://tiles.example.org/{z}/{x}/{y}.png",
                                            "basemap_attribution": "© x"}


def test_help_texts_agree_on_the_log_format_default(capsys: Any) -> None:
    import pytest

    from shadowmatch.cli import main

    for argv in (["--help"], ["serve", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
    out = " ".join(capsys.readouterr().out.split())
    assert "else text; `serve` logs JSON unless told text" in out
    assert "the default for serve" in out and "The other commands default to text" in out
    _ = io
