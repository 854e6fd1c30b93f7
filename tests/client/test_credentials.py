"""The API key goes to the server's origin and nowhere else (reliability issue, item 4: following a redirect,
the client sent ``X-API-Key`` to another origin; httpx strips only ``Authorization``)."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from shadowmatch.client import AsyncClient, Client, RetryPolicy
from shadowmatch.server.launch import ThreadedServer

KEY = "s3cret-key"
OK = {"datasets": []}


class Recorder:
    """A tiny ASGI app: records each request's path and X-API-Key, redirects ``/v1/datasets`` to ``target``."""

    def __init__(self) -> None:
        self.seen: list[tuple[str, str | None]] = []
        self.target: str | None = None

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            return
        headers = dict(scope["headers"])
        self.seen.append((scope["path"], headers.get(b"x-api-key", b"").decode() or None))
        if scope["path"] == "/v1/datasets" and self.target:
            await send({"type": "http.response.start", "status": 307, "headers": [(b"location", self.target.encode())]})
            await send({"type": "http.response.body", "body": b""})
            return
        await send({"type": "http.response.start", "status": 200, "headers": [(b"content-type", b"application/json")]})
        await send({"type": "http.response.body", "body": b'{"datasets": []}'})


@pytest.fixture
def two_origins() -> Iterator[tuple[Recorder, ThreadedServer, Recorder, ThreadedServer]]:
    """Two real uvicorn servers on 127.0.0.1, on two ports: two origins."""
    a, b = Recorder(), Recorder()
    with ThreadedServer(a) as sa, ThreadedServer(b) as sb:
        yield a, sa, b, sb


def test_redirect_to_another_origin_drops_the_key(two_origins: Any, tmp_path: Any) -> None:
    a, sa, b, sb = two_origins
    a.target = f"{sb.url}/elsewhere"
    with Client(sa.url, api_key=KEY, cache_dir=tmp_path) as c:
        assert c.datasets() == []
    assert a.seen == [("/v1/datasets", KEY)]
    assert b.seen == [("/elsewhere", None)]


def test_redirect_within_the_origin_keeps_the_key(two_origins: Any, tmp_path: Any) -> None:
    a, sa, _b, _sb = two_origins
    a.target = f"{sa.url}/v1/other"
    with Client(sa.url, api_key=KEY, cache_dir=tmp_path) as c:
        c.datasets()
    assert a.seen == [("/v1/datasets", KEY), ("/v1/other", KEY)]


def test_async_client_drops_the_key_too(two_origins: Any, tmp_path: Any) -> None:
    a, sa, b, sb = two_origins
    a.target = f"{sb.url}/elsewhere"

    async def go() -> None:
        async with AsyncClient(sa.url, api_key=KEY, cache_dir=tmp_path) as c:
            assert await c.datasets() == []

    asyncio.run(go())
    assert a.seen == [("/v1/datasets", KEY)] and b.seen == [("/elsewhere", None)]


@pytest.mark.parametrize("target", [
    "https://127.0.0.1:{port}/x",  # same host and port, another scheme
    "http://localhost:{port}/x",  # another host name for the same server
    "http://127.0.0.1:{other}/x",  # another port
])
def test_every_other_origin_is_another_origin(tmp_path: Any, target: str) -> None:
    seen: list[tuple[str, str | None]] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append((str(request.url), request.headers.get("x-api-key")))
        if request.url.path == "/v1/datasets":
            return httpx.Response(302, headers={"location": target.format(port=8000, other=8001)})
        return httpx.Response(200, json=OK)

    with Client("http://127.0.0.1:8000", api_key=KEY, cache_dir=tmp_path, transport=httpx.MockTransport(handler),
                retry=RetryPolicy(max_attempts=1)) as c:
        c.datasets()
    assert seen[0][1] == KEY and seen[1][1] is None, seen


def test_absolute_urls_elsewhere_get_no_key(tmp_path: Any) -> None:
    seen: list[str | None] = []

    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("x-api-key"))
        return httpx.Response(200, json=OK)

    with Client("http://127.0.0.1:8000/", api_key=KEY, cache_dir=tmp_path, transport=httpx.MockTransport(handler)) as c:
        c.request("GET", "http://other.example/v1/datasets")
        c.request("GET", "http://127.0.0.1:8000/v1/datasets")  # the origin, spelled out: the key
        c.request("GET", "/v1/datasets")
    assert seen == [None, KEY, KEY]
