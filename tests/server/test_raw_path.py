"""The raw tile path (shadowmatch.server.protocol: tile GETs answered in uvicorn's HTTP protocol, without
ASGI) answers byte for byte as the ASGI path does, on real uvicorn processes with it on and off; pipelined
requests keep their order, and whatever it does not take (HTTP/1.0, a body, Connection: close, CORS, a rate
limit, keys) is still answered by the app."""

from __future__ import annotations

import os
import re
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.server.launch import ServerProcess, start_server

from .conftest import make_test_archive


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_test_archive(tmp_path_factory.mktemp("raw") / "street.pmtiles")


def _servers(archive: Path, **env_extra: str) -> Iterator[dict[bool, ServerProcess]]:
    sps: dict[bool, ServerProcess] = {}
    try:
        for raw in (True, False):
            env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
            env.update(env_extra, SHADOWMATCH_TILE_RAW_PATH=str(raw).lower())
            sps[raw] = start_server({"street": archive}, env=env, serve_args=["--log-format", "text"])
        yield sps
    finally:
        for sp in sps.values():
            sp.stop()


@pytest.fixture(scope="module")
def servers(archive: Path) -> Iterator[dict[bool, ServerProcess]]:
    yield from _servers(archive, SHADOWMATCH_API_KEYS="good")


def exchange(port: int, data: bytes, n_responses: int) -> list[tuple[str, list[tuple[str, str]], bytes]]:
    """Send ``data`` on one connection; read ``n_responses`` responses (status line, headers, body)."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(data)
        buf = b""
        out = []
        while len(out) < n_responses:
            while b"\r\n\r\n" not in buf:
                chunk = s.recv(65536)
                if not chunk:
                    return out
                buf += chunk
            head, buf = buf.split(b"\r\n\r\n", 1)
            lines = head.decode("latin-1").split("\r\n")
            headers = [(k.lower(), v.strip()) for k, _, v in (ln.partition(":") for ln in lines[1:])]
            n = int(dict(headers).get("content-length", "0"))
            while len(buf) < n:
                chunk = s.recv(65536)
                if not chunk:
                    break
                buf += chunk
            out.append((lines[0], headers, buf[:n]))
            buf = buf[n:]
        return out


def comparable(resp: tuple[str, list[tuple[str, str]], bytes]) -> tuple[str, list[tuple[str, str]], bytes]:
    status, headers, body = resp
    keep = [(k, "<id>" if k == "x-request-id" and re.fullmatch("[0-9a-f]{16}", v) else v) for k, v in headers
            if k != "date"]
    body = re.sub(rb'"request_id": ?"[0-9a-f]{16}"', b'"request_id":"<id>"', body)
    return status, sorted(keep), body


def same(servers: dict[bool, ServerProcess], data: bytes, n: int = 1) -> list[tuple[str, list[tuple[str, str]], bytes]]:
    a = [comparable(r) for r in exchange(servers[True].port, data, n)]
    b = [comparable(r) for r in exchange(servers[False].port, data, n)]
    assert len(a) == n and a == b, (data[:200], a, b)
    return a


@pytest.fixture(scope="module")
def tile(archive: Path) -> tuple[str, str]:
    with ArchiveReader(archive) as r:
        t = r.tile_ids()[0]
        return f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", etag_of(bytes(r.get_payload(t) or b""))


def get(path: str, *headers: str, version: str = "1.1") -> bytes:
    return (f"GET {path} HTTP/{version}\r\nHost: x\r\n" + "".join(h + "\r\n" for h in headers) + "\r\n").encode()


def test_same_answers_with_and_without_the_raw_path(servers: dict[bool, ServerProcess], tile: tuple[str, str]) -> None:
    path, etag = tile
    key = "X-API-Key: good"
    assert same(servers, get(path, key))[0][0] == "HTTP/1.1 200 OK"
    assert same(servers, get(path + "?v=abc", key, "X-Request-ID: mine-1"))[0][0] == "HTTP/1.1 200 OK"
    assert same(servers, get(path, key, f"If-None-Match: {etag}"))[0][0] == "HTTP/1.1 304 Not Modified"
    assert same(servers, get(path, key, 'If-None-Match: "other"'))[0][0] == "HTTP/1.1 200 OK"
    for bad in (get(path), get(path, "X-API-Key: bad"), get(path, key, key), get(path, key, "If-None-Match: " + "x" * 3000),
                get("/v1/datasets/street/tiles/19/0/0", key), get("/v1/datasets/nope/tiles/1/0/0", key),
                get(path.replace("/19/", "/%31%39/"), key), get(path, key, version="1.0"),
                get(path, key, "Connection: close"), get(path, key, "Content-Length: 2") + b"xy",
                f"HEAD {path} HTTP/1.1\r\nHost: x\r\n{key}\r\n\r\n".encode()):
        same(servers, bad)


def test_odd_requests_answer_alike(servers: dict[bool, ServerProcess], tile: tuple[str, str]) -> None:
    """What the whole-request reader (a chunk that is one plain GET, read without httptools) must leave to
    the parser, or read the same way."""
    path, _ = tile
    key = "X-API-Key: good"
    odd = [
        f"GET {path} HTTP/1.1\r\nHost : x\r\n{key}\r\n\r\n",  # space before the colon
        f"GET {path} HTTP/1.1\r\nHost: x\r\nX-A: a\r\n b\r\n{key}\r\n\r\n",  # obs-fold
        f"get {path} HTTP/1.1\r\nHost: x\r\n{key}\r\n\r\n",
        f"GET {path}  HTTP/1.1\r\nHost: x\r\n{key}\r\n\r\n",
        f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: keep-alive\r\n{key}   \r\n\r\n",
        f"GET {path} HTTP/1.1\r\nHost: x\r\nConnection: Upgrade\r\nUpgrade: websocket\r\n{key}\r\n\r\n",
        f"GET {path} HTTP/1.1\r\nHost: x\r\nExpect: 100-continue\r\n{key}\r\n\r\n",
        f"GET {path} HTTP/1.1\nHost: x\n{key}\n\n",
        f"GET http://x{path} HTTP/1.1\r\nHost: x\r\n{key}\r\n\r\n",
        f"GET {path}?v=1#frag HTTP/1.1\r\nHost: x\r\n{key}\r\n\r\n",
    ]
    for text in odd:
        same(servers, text.encode())
    same(servers, get(path, key, "X-Note: caf\xe9").replace(b"caf\\xe9", b"caf\xe9"))  # obs-text in a value
    assert same(servers, get(path, "x-api-key:good"))[0][0] == "HTTP/1.1 200 OK"


def test_pipelined_requests_keep_their_order(servers: dict[bool, ServerProcess], tile: tuple[str, str]) -> None:
    path, _ = tile
    key = "X-API-Key: good"
    reqs = [get(path, key), get("/healthz"), get(path, key, "X-Request-ID: second"), get("/v1/datasets", key),
            get(path, key, "X-Request-ID: third")]
    out = same(servers, b"".join(reqs), len(reqs))
    assert [dict(h).get("x-request-id") for _, h, _ in out][2::2] == ["second", "third"]
    assert out[1][2] == b'{"status":"ok"}' or b"ok" in out[1][2]


def test_counted_in_the_metrics_like_the_route(servers: dict[bool, ServerProcess], tile: tuple[str, str]) -> None:
    path, _ = tile
    for raw, sp in servers.items():
        exchange(sp.port, get(path, "X-API-Key: good") * 3, 3)
        _, _, body = exchange(sp.port, get("/metrics"), 1)[0]
        text = body.decode()
        assert re.search(r'shadowmatch_http_requests_total\{method="GET",route="/v1/datasets/\{dataset\}/tiles/'
                         r'\{z\}/\{x\}/\{y\}",status="200"\} [1-9]', text), raw
        assert re.search(r'shadowmatch_tiles_served_total\{dataset="street",result="200"\} [1-9]', text), raw


def test_cors_and_rate_limits_go_through_the_app(archive: Path, tile: tuple[str, str]) -> None:
    path, _ = tile
    for sps in _servers(archive, SHADOWMATCH_CORS_ORIGINS="https://app.example", SHADOWMATCH_RATE_LIMIT_PER_S="1",
                        SHADOWMATCH_RATE_LIMIT_BURST="2"):
        out = same(sps, get(path, "Origin: https://app.example") * 4, 4)
        assert [s for s, _, _ in out] == ["HTTP/1.1 200 OK"] * 2 + ["HTTP/1.1 429 Too Many Requests"] * 2
        assert ("access-control-allow-origin", "https://app.example") in out[0][1]


def test_batched_metrics_add_up_like_single_observations() -> None:
    from prometheus_client import CollectorRegistry, Histogram, generate_latest

    from shadowmatch.server.metrics import _LATENCY_BUCKETS_S, Metrics

    m = Metrics(lambda: [])
    ref = Histogram("ref_seconds", "reference", buckets=_LATENCY_BUCKETS_S, registry=(reg := CollectorRegistry()))
    durations = [0.0001 * (i % 37) ** 2 for i in range(1300)] + [0.0005, 0.001, 20.0]  # bounds and beyond
    for d in durations:
        m.request_done("GET", "/r", 200, d)
        m.tile_served("ds", "200", 10)
        ref.observe(d)
    text = m.render().decode()
    mine = re.findall(r'shadowmatch_http_request_duration_seconds_bucket\{le="([^"]+)",method="GET",route="/r"\} (\S+)',
                      text)
    theirs = re.findall(r'ref_seconds_bucket\{le="([^"]+)"\} (\S+)', generate_latest(reg).decode())
    assert mine and mine == theirs
    assert f'shadowmatch_http_requests_total{{method="GET",route="/r",status="200"}} {len(durations)}.0' in text
    assert f'shadowmatch_tile_bytes_served_total{{dataset="ds"}} {10.0 * len(durations)}' in text
