"""The caching proxy that docker/compose.yaml puts in front of the API: a real nginx on 127.0.0.1 running the
shipped docker/nginx-cache.conf (only its upstream, port and cache folder replaced) in front of a real uvicorn.

A tile's second GET is a cache hit with the same bytes and ETag; a conditional GET is answered 304 from the
cache; other paths pass through uncached; with API keys the cache keeps a copy per key (``Vary: X-API-Key``)
and never hands it to a request without the key. Skipped when nginx is not installed (.ci/run installs it,
and fails without it: $SHADOWMATCH_REQUIRE)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.app import create_app
from shadowmatch.server.launch import ThreadedServer
from shadowmatch.server.settings import Settings
from tests.support.nginx import nginx_exe
from tests.support.tooling import need

from .cache_proxy import REPO, CacheProxy

COMPOSE = REPO / "docker" / "compose.yaml"


@pytest.fixture(scope="module")
def tile_url(archive_path: Path) -> str:
    with ArchiveReader(archive_path) as r:
        t = r.tile_ids()[0]
    return f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"


def _proxy(archive_path: Path, **settings: object) -> Iterator[tuple[str, str]]:
    need("nginx", nginx_exe() is not None, "nginx is not installed (apt-get install nginx-light)")
    app = create_app(Settings(archives=[f"street={archive_path}"], access_log=False, **settings))  # type: ignore[arg-type]
    with ThreadedServer(app) as srv:
        proxy = CacheProxy(f"127.0.0.1:{srv.port}")
        try:
            yield proxy.url, srv.url
        finally:
            proxy.stop()


@pytest.fixture(scope="module")
def proxied(archive_path: Path) -> Iterator[tuple[str, str]]:
    yield from _proxy(archive_path)


@pytest.fixture(scope="module")
def proxied_with_keys(archive_path: Path) -> Iterator[tuple[str, str]]:
    yield from _proxy(archive_path, api_keys=["k1", "k2"])


def test_compose_runs_the_shipped_config() -> None:
    yaml = pytest.importorskip("yaml")
    cache = yaml.safe_load(COMPOSE.read_text())["services"]["cache"]
    assert "./nginx-cache.conf:/etc/nginx/conf.d/default.conf:ro" in cache["volumes"]
    assert cache["depends_on"]["api"]["condition"] == "service_healthy"
    assert cache["mem_limit"] and cache["memswap_limit"] == cache["mem_limit"]


def test_second_tile_get_is_a_cache_hit_with_the_same_bytes(proxied: tuple[str, str], tile_url: str) -> None:
    proxy, direct = proxied
    origin = httpx.get(direct + tile_url)
    first = httpx.get(proxy + tile_url)
    second = httpx.get(proxy + tile_url)
    assert origin.status_code == first.status_code == second.status_code == 200
    assert first.headers["x-cache-status"] == "MISS"
    assert second.headers["x-cache-status"] == "HIT"
    assert first.content == second.content == origin.content
    assert first.headers["etag"] == second.headers["etag"] == origin.headers["etag"]
    assert second.headers["cache-control"] == origin.headers["cache-control"]
    assert second.headers["content-type"] == origin.headers["content-type"]
    assert second.headers["x-request-id"] != first.headers["x-request-id"]  # each answer its own id
    # a conditional GET is answered from the cache
    again = httpx.get(proxy + tile_url, headers={"If-None-Match": first.headers["etag"]})
    assert again.status_code == 304 and again.headers["x-cache-status"] == "HIT" and again.content == b""


def test_other_paths_pass_through_uncached(proxied: tuple[str, str]) -> None:
    proxy, _ = proxied
    for _ in range(2):
        r = httpx.get(proxy + "/v1/datasets")
        assert r.status_code == 200 and r.json()["datasets"][0]["id"] == "street"
        assert "x-cache-status" not in r.headers
    missing = httpx.get(proxy + "/v1/datasets/street/tiles/0/0/0")
    assert missing.status_code == 404 and missing.json()["error"] == "not_found"
    assert httpx.get(proxy + "/v1/datasets/street/tiles/0/0/0").headers["x-cache-status"] != "HIT"


def test_with_keys_the_cache_never_answers_a_request_without_the_key(
        proxied_with_keys: tuple[str, str], tile_url: str) -> None:
    proxy, _ = proxied_with_keys
    k1 = {"X-API-Key": "k1"}
    assert httpx.get(proxy + tile_url, headers=k1).status_code == 200
    hit = httpx.get(proxy + tile_url, headers=k1)
    assert hit.status_code == 200 and hit.headers["x-cache-status"] == "HIT"
    assert "x-api-key" in hit.headers["vary"].lower()
    assert httpx.get(proxy + tile_url).status_code == 401
    assert httpx.get(proxy + tile_url, headers={"X-API-Key": "nope"}).status_code == 403
    other = httpx.get(proxy + tile_url, headers={"X-API-Key": "k2"})
    assert other.status_code == 200 and other.headers["x-cache-status"] != "HIT"
