"""HTTP conventions: HEAD, gzip for JSON, ETag/Cache-Control on metadata, Vary, RateLimit-*, TileJSON against
the spec's own schema, and an OpenAPI whose examples, headers and per-route errors are true of real answers."""

from __future__ import annotations

import asyncio
import copy
import gzip
import json
from pathlib import Path
from typing import Any

import httpx
import jsonschema
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.server.app import create_app
from shadowmatch.server.conventions import accepts_gzip
from shadowmatch.server.openapi import OPERATIONS
from tests.support.navfile import write_gps_nav

from .test_app import call, epoch_json

TILEJSON_SCHEMA = json.loads((Path(__file__).parent / "tilejson" / "schema-3.0.0.json").read_text())
KEY = {"X-API-Key": "k"}


@pytest.fixture
def tiles(archive_path: Path) -> list[TileId]:
    with ArchiveReader(archive_path) as r:
        return r.tile_ids()


def _same_headers(r: httpx.Response) -> dict[str, str]:
    return {k: v for k, v in r.headers.items() if k not in ("date", "x-request-id")}


def _get_paths(tiles: list[TileId]) -> list[str]:
    t = tiles[0]
    return ["/v1/datasets", "/v1/datasets/street", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}",
            "/v1/datasets/street/tiles?bbox=114.171,22.297,114.172,22.298", "/healthz", "/readyz", "/metrics",
            "/openapi.json", "/", "/docs", "/v1/datasets/nope", "/v1/datasets/street/tiles/19/1/1", "/nowhere"]


@pytest.mark.parametrize("fast", [True, False])
def test_head_wherever_get_works(make_settings: Any, tiles: list[TileId], fast: bool) -> None:
    app = create_app(make_settings(tile_fast_path=fast))
    for path in _get_paths(tiles):
        for h in ({}, {"Accept-Encoding": "gzip"}):
            g = call(app, "GET", path, headers=h)
            r = call(app, "HEAD", path, headers=h)
            assert r.status_code == g.status_code, path
            assert r.content == b"", path
            hg, hr = _same_headers(g), _same_headers(r)
            if path == "/metrics":  # the counters moved between the two requests
                hg.pop("content-length"), hr.pop("content-length")
            assert hr == hg, path
    r = call(app, "HEAD", "/v1/match")
    assert r.status_code == 405 and r.headers["allow"] == "POST"
    r = call(app, "POST", "/v1/datasets")
    assert r.status_code == 405 and r.headers["allow"] == "GET, HEAD"
    m = call(app, "GET", "/metrics").text
    assert 'method="HEAD",route="/v1/datasets/{dataset}"' in m  # the access log and metrics say HEAD


def test_head_over_real_http(make_settings: Any, tiles: list[TileId], live_server: Any) -> None:
    """uvicorn sends no body for a HEAD and keeps the connection usable (Content-Length is the GET's)."""
    srv = live_server(create_app(make_settings()))
    t = tiles[0]
    with httpx.Client(base_url=srv.url) as c:
        for path in ("/v1/datasets/street", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", "/healthz"):
            g = c.get(path)
            r = c.head(path)
            assert r.status_code == 200 and r.content == b""
            assert r.headers["content-length"] == g.headers["content-length"] == str(g.num_bytes_downloaded)
        assert c.get("/healthz").json() == {"status": "ok"}  # the same connection still works


def test_gzip_for_json_only(make_settings: Any, tiles: list[TileId]) -> None:
    app = create_app(make_settings())
    t = tiles[0]
    r = call(app, "GET", "/v1/datasets/street", headers={"Accept-Encoding": "gzip"})
    assert r.headers["content-encoding"] == "gzip" and "Accept-Encoding" in r.headers["vary"]
    raw = call(app, "GET", "/v1/datasets/street", headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in raw.headers and "Accept-Encoding" in raw.headers["vary"]
    assert r.json() == raw.json() and int(r.headers["content-length"]) < len(raw.content)
    assert call(app, "GET", "/openapi.json", headers={"Accept-Encoding": "gzip;q=0.5, br"}).headers[
        "content-encoding"] == "gzip"
    small = call(app, "GET", "/healthz", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in small.headers  # under 512 bytes
    for fast in (True, False):
        app2 = create_app(make_settings(tile_fast_path=fast))
        tile = call(app2, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", headers={"Accept-Encoding": "gzip"})
        assert "content-encoding" not in tile.headers and "vary" not in tile.headers

    async def raw_body() -> bytes:  # the bytes on the wire really are gzip (httpx above decoded them)
        sent: list[bytes] = []
        scope = {"type": "http", "method": "GET", "path": "/v1/datasets/street", "raw_path": b"/v1/datasets/street",
                 "query_string": b"", "headers": [(b"host", b"test"), (b"accept-encoding", b"gzip")], "scheme": "http",
                 "server": ("t", 80), "client": ("127.0.0.1", 1), "root_path": "", "http_version": "1.1"}

        async def receive() -> dict[str, Any]:
            return {"type": "http.request", "body": b"", "more_body": False}

        async def send(m: dict[str, Any]) -> None:
            if m["type"] == "http.response.body":
                sent.append(m.get("body", b""))

        await app(scope, receive, send)
        return b"".join(sent)

    assert json.loads(gzip.decompress(asyncio.run(raw_body()))) == raw.json()


@pytest.mark.parametrize(("value", "ok"), [
    (None, False), ("", False), ("gzip", True), ("GZIP", True), ("br, gzip;q=0.1", True), ("gzip;q=0", False),
    ("*", True), ("*;q=0", False), ("identity", False), ("gzip;q=0, *", False), ("deflate, *;q=0.2", True),
])
def test_accept_encoding_parsing(value: str | None, ok: bool) -> None:
    assert accepts_gzip(value) is ok


@pytest.mark.parametrize("path", ["/v1/datasets", "/v1/datasets/street",
                                  "/v1/datasets/street/tiles?bbox=114.171,22.297,114.172,22.298"])
def test_metadata_etag_and_cache_control(make_settings: Any, path: str) -> None:
    app = create_app(make_settings(metadata_max_age_s=120))
    r = call(app, "GET", path)
    etag = r.headers["etag"]
    assert etag.startswith('W/"') and len(etag) == 36
    assert r.headers["cache-control"] == "public, max-age=120"
    for inm in (etag, etag.removeprefix("W/"), f'"x", {etag}', "*"):
        n = call(app, "GET", path, headers={"If-None-Match": inm})
        assert n.status_code == 304 and n.content == b"", inm
        assert n.headers["etag"] == etag and n.headers["cache-control"] == r.headers["cache-control"]
        assert n.headers["vary"] == r.headers["vary"]
    assert call(app, "GET", path, headers={"If-None-Match": '"other"'}).status_code == 200
    # the same body gives the same ETag (another request, another app)
    assert call(create_app(make_settings(metadata_max_age_s=120)), "GET", path).headers["etag"] == etag


def test_vary_api_key_when_keys_are_on(make_settings: Any, tiles: list[TileId]) -> None:
    t = tiles[0]
    tile = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"
    for fast in (True, False):
        on = create_app(make_settings(api_keys=["k"], tile_fast_path=fast))
        off = create_app(make_settings(tile_fast_path=fast))
        for path in (tile, "/v1/datasets/street", "/v1/datasets"):
            assert "X-API-Key" in call(on, "GET", path, headers=KEY).headers["vary"], (fast, path)
            assert "X-API-Key" not in call(off, "GET", path).headers.get("vary", ""), (fast, path)
        assert "X-API-Key" in call(on, "GET", tile).headers["vary"]  # the 401 too
        etag = call(on, "GET", tile, headers=KEY).headers["etag"]
        assert call(on, "GET", tile, headers={**KEY, "If-None-Match": etag}).headers["vary"] == "X-API-Key"
        assert "X-API-Key" not in call(on, "GET", "/healthz").headers["vary"]  # outside /v1: no key needed


def _tilejson(app: Any) -> dict[str, Any]:
    r = call(app, "GET", "/v1/datasets/street")
    assert r.status_code == 200
    return dict(r.json())


def test_tilejson_passes_the_specs_schema(make_settings: Any) -> None:
    app = create_app(make_settings())
    tj = _tilejson(app)
    jsonschema.validate(tj, TILEJSON_SCHEMA)
    assert tj["vector_layers"] == [] and tj["tilejson"] == "3.0.0"
    assert tj["minzoom"] <= tj["center"][2] <= tj["maxzoom"] and isinstance(tj["center"][2], int)
    b = tj["bounds"]
    assert b[0] <= tj["center"][0] <= b[2] and b[1] <= tj["center"][1] <= b[3]
    assert all(u.startswith("http://") for u in tj["tiles"])  # absolute (spec §3.2)
    # an archive without attribution: the key is left out, not null (the schema wants a string)
    ds = app.state.shadowmatch.datasets.get("street")
    saved = ds.metadata["attribution"]
    try:
        ds.metadata["attribution"] = None
        tj = _tilejson(app)
    finally:
        ds.metadata["attribution"] = saved
    jsonschema.validate(tj, TILEJSON_SCHEMA)
    assert "attribution" not in tj
    bad = copy.deepcopy(tj)
    del bad["vector_layers"]  # the schema really requires it
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, TILEJSON_SCHEMA)


# --- rate limits -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("fast", [True, False])
def test_ratelimit_headers(make_settings: Any, tiles: list[TileId], fast: bool) -> None:
    t = tiles[0]
    app = create_app(make_settings(rate_limit_per_s=0.5, rate_limit_burst=3, tile_fast_path=fast))
    url = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"
    rs = [call(app, "GET", url) for _ in range(4)]
    assert [r.status_code for r in rs] == [200, 200, 200, 429]
    assert [r.headers["ratelimit-remaining"] for r in rs] == ["2", "1", "0", "0"]
    assert {r.headers["ratelimit-limit"] for r in rs} == {"3"}
    assert {r.headers["ratelimit-policy"] for r in rs} == {"3;w=6"}
    assert all(1 <= int(r.headers["ratelimit-reset"]) <= 2 for r in rs)
    assert rs[3].headers["retry-after"] == rs[3].headers["ratelimit-reset"]
    assert "ratelimit-limit" not in call(app, "GET", "/healthz").headers  # no limit outside /v1
    off = create_app(make_settings())
    assert "ratelimit-limit" not in call(off, "GET", url).headers


def test_shared_limiter_memory_storage() -> None:
    from shadowmatch.server.errors import RateLimitedError
    from shadowmatch.server.security import SharedLimiter

    lim = SharedLimiter(1.0, 3, "memory://")
    states = [lim.take("a") for _ in range(3)]
    assert [s.remaining for s in states if s] == [2, 1, 0] and states[0] and states[0].window_s == 3
    with pytest.raises(RateLimitedError) as ei:
        lim.take("a")
    assert ei.value.state.remaining == 0 and ei.value.retry_after_s >= 1
    assert lim.take("b") is not None  # another caller, its own quota


def test_shared_limiter_fails_open(caplog: pytest.LogCaptureFixture) -> None:
    pytest.importorskip("redis")
    from shadowmatch.server.launch import free_port
    from shadowmatch.server.security import SharedLimiter

    lim = SharedLimiter(1.0, 1, f"redis://127.0.0.1:{free_port()}/0")  # nothing listens there
    with caplog.at_level("WARNING", logger="shadowmatch.server"):
        assert lim.take("a") is None and lim.take("a") is None  # let through, not refused
    assert sum("not reachable" in r.getMessage() for r in caplog.records) == 1  # said once, not per request


def test_rate_limit_storage_setting(make_settings: Any) -> None:
    from pydantic import ValidationError

    from shadowmatch.server.security import SharedLimiter, TokenBucketLimiter

    assert isinstance(create_app(make_settings(rate_limit_per_s=1)).state.shadowmatch.limiter, TokenBucketLimiter)
    app = create_app(make_settings(rate_limit_per_s=1, rate_limit_storage="memory://"))
    assert isinstance(app.state.shadowmatch.limiter, SharedLimiter)
    with pytest.raises(ValidationError, match="storage URI"):
        make_settings(rate_limit_storage="localhost:6379")


# --- OpenAPI: examples valid, per-route errors and declared headers true of real answers -----------------


def _validator(spec: dict[str, Any], schema: dict[str, Any]) -> jsonschema.Draft202012Validator:
    return jsonschema.Draft202012Validator({**schema, "components": spec["components"]})


def test_openapi_examples_match_their_schemas(make_settings: Any) -> None:
    app = create_app(make_settings(api_keys=["k"], rate_limit_per_s=1))
    spec = call(app, "GET", "/openapi.json", headers=KEY).json()
    n = 0
    for item in spec["paths"].values():
        for op in item.values():
            for media in op.get("requestBody", {}).get("content", {}).values():
                if "example" in media and "$ref" in media.get("schema", {}):
                    _validator(spec, media["schema"]).validate(media["example"])
                    n += 1
            for status, resp in op["responses"].items():
                for media in resp.get("content", {}).values():
                    if "example" in media:
                        _validator(spec, media["schema"]).validate(media["example"])
                        n += 1
                assert resp["headers"]["X-Request-ID"]["required"] is True, (op["operationId"], status)
    assert n >= 40


def _bodies() -> dict[str, Any]:
    return {"epoch": {"epoch": epoch_json()}, "batch": {"epochs": [epoch_json()]}}


READ_TIMEOUT_S = 0.5


async def _stalled_body() -> Any:
    """A body whose second part never comes (within the apps' read timeout)."""
    yield b'{"epoch":'
    await asyncio.sleep(30 * READ_TIMEOUT_S)
    yield b"{}}"


def _cases(t: TileId, etags: dict[str, str]) -> list[tuple[str, int, str, str, dict[str, Any]]]:
    """(operation, status, method, url, httpx kwargs) for every declared answer that a request can cause."""
    tile = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"
    manifest = "/v1/datasets/street/tiles?bbox=114.171,22.297,114.172,22.298"
    e = _bodies()
    big = {"epoch": epoch_json(), "pad": "x" * 70_000}
    out: list[tuple[str, int, str, str, dict[str, Any]]] = []
    for op, url in (("list_datasets", "/v1/datasets"), ("get_tilejson", "/v1/datasets/street"),
                    ("get_tile", tile), ("get_tile_manifest", manifest), ("list_nav", "/v1/nav"),
                    ("get_nav_file", "/v1/nav/test.nav")):
        out += [(op, 200, "GET", url, {}), (op, 304, "GET", url, {"headers": {"If-None-Match": etags[url]}}),
                (op, 401, "GET", url, {"headers": {"X-API-Key": None}}),
                (op, 403, "GET", url, {"headers": {"X-API-Key": "wrong"}}), (op, 429, "GET", url, {})]
    out += [
        ("get_tilejson", 404, "GET", "/v1/datasets/nope", {}),
        ("get_tilejson", 422, "GET", "/v1/datasets/" + "a" * 65, {}),
        ("get_tile", 400, "GET", "/v1/datasets/street/tiles/3/9/0", {}),
        ("get_tile", 404, "GET", "/v1/datasets/street/tiles/19/1/1", {}),
        ("get_tile", 422, "GET", "/v1/datasets/street/tiles/99/1/1", {}),
        ("get_tile_manifest", 400, "GET", "/v1/datasets/street/tiles?bbox=100,10,120,30", {}),
        ("get_tile_manifest", 404, "GET", "/v1/datasets/nope/tiles?bbox=1,2,3,4", {}),
        ("get_tile_manifest", 422, "GET", "/v1/datasets/street/tiles?bbox=1,2,3", {}),
        ("get_nav_file", 404, "GET", "/v1/nav/nope.nav", {}),
        ("get_nav_file", 422, "GET", "/v1/nav/" + "n" * 256, {}),
    ]
    for op, url, body in (("match_epoch", "/v1/match", e["epoch"]), ("match_batch", "/v1/match/batch", e["batch"])):
        out += [
            (op, 200, "POST", url, {"json": {**body, "dataset": "street"}}),
            (op, 400, "POST", url, {"json": body}),  # two datasets served, none named
            (op, 401, "POST", url, {"json": body, "headers": {"X-API-Key": None}}),
            (op, 403, "POST", url, {"json": body, "headers": {"X-API-Key": "wrong"}}),
            (op, 404, "POST", url, {"json": {**body, "dataset": "nope"}}),
            (op, 413, "POST", url, {"json": big}),
            (op, 422, "POST", url, {"json": {**body, "dataset": "street", "epochs": "no"} if op == "match_batch"
                                    else {"dataset": "street", "epoch": epoch_json(n_sat=3) | {"satellites": [
                                        {**epoch_json()["satellites"][0], "az_deg": 400.0}]}}}),
            (op, 429, "POST", url, {"json": {**body, "dataset": "street"}}),
        ]
        out.append((op, 408, "POST", url, {"content": _stalled_body(), "headers": {"Content-Type": "application/json"}}))
    out.append(("match_batch", 415, "POST", "/v1/match/batch", {"content": b"<x/>",
                                                                "headers": {"Content-Type": "application/xml"}}))
    out.append(("match_epoch", 415, "POST", "/v1/match", {"content": b"$GPGGA", "headers": {"Content-Type": "text/plain"}}))
    out += [("healthz", 200, "GET", "/healthz", {}), ("readyz", 200, "GET", "/readyz", {}),
            ("metrics", 200, "GET", "/metrics", {})]
    return out


NOT_DRIVEN = {("match_epoch", 503), ("match_batch", 503), ("readyz", 503)}
"""Declared answers the test does not cause: a corrupt or unreachable archive read while matching
(test_hostile_origin covers it), a corrupt archive at /readyz (test_app.test_readyz_verification covers that one)."""


def test_every_declared_answer_is_real(make_settings: Any, archive_path: Path, tiles: list[TileId],
                                      tmp_path: Path) -> None:
    """Each operation's declared statuses are exactly those a request can cause; each real answer has the
    declared required headers and a body that validates against the declared schema."""
    from datetime import UTC, datetime

    keys = ["k"] + [f"t{i}" for i in range(40)]
    nav = write_gps_nav(tmp_path / "test.nav", datetime(2021, 5, 19, 2, 0, tzinfo=UTC))
    settings = dict(archives=[f"street={archive_path}", f"other={archive_path}"], api_keys=keys, nav=[str(nav)],
                    max_body_bytes=64 * 1024, max_manifest_tiles=100, read_timeout_s=READ_TIMEOUT_S)
    app = create_app(make_settings(**settings, rate_limit_per_s=1000, rate_limit_burst=1000))
    tight = create_app(make_settings(**settings, rate_limit_per_s=0.001, rate_limit_burst=1))
    spec = call(app, "GET", "/openapi.json", headers=KEY).json()
    ops = {op["operationId"]: op for item in spec["paths"].values() for op in item.values()}
    t = tiles[0]
    etags = {u: call(app, "GET", u, headers=KEY).headers["etag"] for u in (
        "/v1/datasets", "/v1/datasets/street", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}",
        "/v1/datasets/street/tiles?bbox=114.171,22.297,114.172,22.298", "/v1/nav", "/v1/nav/test.nav")}
    seen: set[tuple[str, int]] = set()
    for i, (op_id, status, method, url, kw) in enumerate(_cases(t, etags)):
        headers = {**KEY, **kw.pop("headers", {})}
        headers = {k: v for k, v in headers.items() if v is not None}
        target = app
        if status == 429:  # a key of its own on the tight app: the first request passes, the second is refused
            target, headers["X-API-Key"] = tight, f"t{i % 40}"
            call(target, method, url, headers=headers, **copy.deepcopy(kw))
        r = call(target, method, url, headers=headers, **kw)
        assert r.status_code == status, (op_id, status, url, r.text[:300])
        declared = ops[op_id]["responses"].get(str(status))
        assert declared is not None, f"{op_id} answered {status}, which its OpenAPI entry does not list"
        for name, h in declared.get("headers", {}).items():
            if h.get("required"):
                assert name.lower() in r.headers, (op_id, status, name)
        for media, content in declared.get("content", {}).items():
            if media in ("application/json", "application/problem+json") and "schema" in content:
                _validator(spec, content["schema"]).validate(r.json())
                if status >= 400:
                    assert r.json()["error"] == content["example"]["error"], (op_id, status)
        seen.add((op_id, status))
    for op_id, op in ops.items():
        for status in op["responses"]:
            assert (op_id, int(status)) in seen | NOT_DRIVEN, f"{op_id} declares {status} and no test causes it"
    assert set(ops) == set(OPERATIONS)


def test_ratelimit_headers_declared_only_with_a_limit(make_settings: Any) -> None:
    plain = call(create_app(make_settings()), "GET", "/openapi.json").json()
    limited = call(create_app(make_settings(rate_limit_per_s=1)), "GET", "/openapi.json").json()
    h_plain = plain["paths"]["/v1/datasets"]["get"]["responses"]["200"]["headers"]
    h_lim = limited["paths"]["/v1/datasets"]["get"]["responses"]["200"]["headers"]
    assert "RateLimit-Limit" not in h_plain and "RateLimit-Limit" in h_lim
    assert "401" not in plain["paths"]["/v1/datasets"]["get"]["responses"]
