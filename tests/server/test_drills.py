"""Fault drills against a real ``shadowmatch serve`` on 127.0.0.1: half-open connections are closed after
the read timeout (reliability issue, item 9: 400 half-sent connections stayed open for 40 s), and a worker
SIGKILLed under load is replaced while the other keeps answering.

A half-sent *body* is the app's to time out (a JSON 408, with any server). Half-sent *headers* never reach
an ASGI app, and uvicorn has no timeout for them: that is the caching proxy's job (docs/deploy.md), so
those drills run through the shipped docker/nginx-cache.conf in front of the same server."""

from __future__ import annotations

import os
import signal
import socket
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.server.launch import running_server
from tests.support.nginx import nginx_exe
from tests.support.tooling import need

from .cache_proxy import CacheProxy

READ_TIMEOUT_S = 1.0


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update({"SHADOWMATCH_ACCESS_LOG": "false", "SHADOWMATCH_LOG_FORMAT": "text"}, **extra)
    return env


def _read_until_closed(s: socket.socket, limit_s: float) -> tuple[bytes, float]:
    """Everything the server sends until it closes the connection, and when it closed (s after now)."""
    t0 = time.monotonic()
    s.settimeout(limit_s)
    data = b""
    try:
        while chunk := s.recv(65536):
            data += chunk
    except TimeoutError:
        return data, float("inf")
    except ConnectionResetError:
        pass
    return data, time.monotonic() - t0


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from .conftest import make_test_archive

    path = make_test_archive(tmp_path_factory.mktemp("drill") / "street.pmtiles")
    with running_server({"street": path}, env=_env(SHADOWMATCH_READ_TIMEOUT_S=str(READ_TIMEOUT_S))) as srv:
        yield srv


@pytest.fixture(scope="module")
def proxy(server: Any) -> Any:
    """The shipped caching proxy in front of ``server``, with the same read timeout (``.port``, ``.url``)."""
    need("nginx", nginx_exe() is not None, "nginx is not installed (apt-get install nginx-light)")
    p = CacheProxy(f"127.0.0.1:{server.port}", read_timeout_s=READ_TIMEOUT_S)
    try:
        yield p
    finally:
        p.stop()


_BODY_STALLED = (b"POST /v1/match HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 b"Content-Length: 1000\r\n\r\n{\"epoch\":")


def test_half_sent_body_is_the_apps_408(server: Any) -> None:
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as s:
        s.sendall(_BODY_STALLED)
        data, closed_after = _read_until_closed(s, 10 * READ_TIMEOUT_S)
    assert READ_TIMEOUT_S * 0.8 <= closed_after <= READ_TIMEOUT_S + 3.0, closed_after
    assert b'"request_timeout"' in data, data[:300]


@pytest.mark.parametrize("sent", [
    b"",  # connected, sent nothing
    b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: 1\r\n",  # headers never finished
    b"GET /hea",  # half a request line
    _BODY_STALLED,  # headers complete, body half sent
])
def test_half_open_connection_to_the_proxy_is_closed_after_the_read_timeout(proxy: Any, sent: bytes) -> None:
    with socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        s.sendall(sent)
        data, closed_after = _read_until_closed(s, 10 * READ_TIMEOUT_S)
    assert READ_TIMEOUT_S * 0.8 <= closed_after <= READ_TIMEOUT_S + 3.0, closed_after
    assert not data.startswith(b"HTTP/1.1 2"), data[:300]


def test_many_half_open_connections_do_not_stay_and_do_not_block(proxy: Any) -> None:
    socks = [socket.create_connection(("127.0.0.1", proxy.port), timeout=5) for _ in range(100)]
    try:
        for i, s in enumerate(socks):
            s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n" if i % 2 else b"POST /v1/match HTTP/1.1\r\n"
                      b"Host: x\r\nContent-Length: 50\r\n\r\n{")
        assert httpx.get(f"{proxy.url}/healthz", timeout=5).status_code == 200  # still answering meanwhile
        t0 = time.monotonic()
        for s in socks:
            _, closed_after = _read_until_closed(s, max(0.1, 10 * READ_TIMEOUT_S - (time.monotonic() - t0)))
            assert closed_after != float("inf")
        assert time.monotonic() - t0 <= READ_TIMEOUT_S + 4.0
    finally:
        for s in socks:
            s.close()


def test_keep_alive_connection_gets_a_deadline_per_request(proxy: Any) -> None:
    with socket.create_connection(("127.0.0.1", proxy.port), timeout=5) as s:
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n\r\n")
        time.sleep(0.2)
        first = s.recv(65536)
        assert first.startswith(b"HTTP/1.1 200"), first
        time.sleep(READ_TIMEOUT_S * 0.6)  # well within the keep-alive timeout
        s.sendall(b"GET /healthz HTTP/1.1\r\nHost: x\r\n")  # the next request, never finished
        data, closed_after = _read_until_closed(s, 10 * READ_TIMEOUT_S)
    assert READ_TIMEOUT_S * 0.8 <= closed_after <= READ_TIMEOUT_S + 3.0, closed_after
    assert not data.startswith(b"HTTP/1.1 2"), data[:300]


@pytest.mark.slow
def test_a_worker_killed_under_load_is_replaced_and_the_other_keeps_answering(tmp_path: Path) -> None:
    psutil = pytest.importorskip("psutil")
    from .conftest import make_test_archive

    path = make_test_archive(tmp_path / "street.pmtiles")
    with running_server({"street": path}, serve_args=["--workers", "2"], env=_env(), timeout_s=90) as srv:
        parent = psutil.Process(srv.proc.pid)

        def http_workers() -> list[int]:
            pids = []
            for c in parent.children():
                try:
                    if c.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(c.cmdline()):
                        pids.append(c.pid)
                except psutil.NoSuchProcess:  # (gone between the listing and the look: the killed worker, reaped)
                    continue
            return sorted(pids)

        deadline = time.monotonic() + 30
        while len(http_workers()) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        before = http_workers()
        assert len(before) == 2, before
        results: list[tuple[float, int | str]] = []
        stop = threading.Event()

        def load() -> None:
            # no keep-alive: a new connection each time, which the kernel gives to a live worker
            with httpx.Client(base_url=srv.url, timeout=5, limits=httpx.Limits(max_keepalive_connections=0)) as c:
                while not stop.is_set():
                    t = time.monotonic()
                    try:
                        results.append((t, c.get("/v1/datasets").status_code))
                    except httpx.HTTPError as exc:
                        results.append((t, type(exc).__name__))

        threads = [threading.Thread(target=load) for _ in range(4)]
        for th in threads:
            th.start()
        time.sleep(1.0)
        t_kill = time.monotonic()
        os.kill(before[0], signal.SIGKILL)
        replaced: list[int] = []
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            now = http_workers()
            if len(now) == 2 and before[0] not in now:
                replaced = now
                print(f"worker {before[0]} killed; replaced by {set(now) - set(before)} after "
                      f"{time.monotonic() - t_kill:.1f} s")
                break
            time.sleep(0.1)
        time.sleep(1.0)
        stop.set()
        for th in threads:
            th.join()
    assert replaced and before[1] in replaced, (before, replaced)
    outcomes = Counter(r for _, r in results)
    after_kill = [r for t, r in results if t > t_kill + 0.5]
    assert after_kill and all(r == 200 for r in after_kill), Counter(after_kill)  # the other worker answered
    assert outcomes[200] > 50 and sum(n for r, n in outcomes.items() if r != 200) <= 8, outcomes
