"""One rate limit for several server processes: two ``shadowmatch serve`` replicas share a Redis.

Redis is Debian's ``redis-server``, started here on 127.0.0.1 and a free port (no persistence) and stopped
after the test; ``.ci/run`` installs it. Without ``redis-server`` or the ``redis`` package the test skips,
unless ``$SHADOWMATCH_REQUIRE`` names ``redis`` (CI), where that is a failure.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.app import create_app
from shadowmatch.server.launch import LOOPBACK, free_port, start_server

from ..support.tooling import need
from .test_app import call


@pytest.fixture
def redis_url() -> Iterator[str]:
    exe = shutil.which("redis-server")
    need("redis", exe is not None, "redis-server is not installed (Debian: apt-get install redis-server)")
    try:
        import redis  # noqa: F401  (the client the limits package uses)
    except ImportError:
        need("redis", False, "the redis package is not installed (pip install 'shadowmatch-server[redis]')")
    assert exe is not None
    port = free_port()
    proc = subprocess.Popen([exe, "--port", str(port), "--bind", LOOPBACK, "--save", "", "--appendonly", "no",
                             "--daemonize", "no", "--protected-mode", "yes"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        import redis as redis_client

        deadline = time.monotonic() + 10
        while True:
            try:
                redis_client.Redis(host=LOOPBACK, port=port, socket_timeout=1).ping()
                break
            except redis_client.exceptions.ConnectionError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"redis-server did not start on port {port}") from None
                time.sleep(0.05)
        yield f"redis://{LOOPBACK}:{port}/0"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_two_replicas_share_one_limit(redis_url: str, archive_path: Path) -> None:
    with ArchiveReader(archive_path) as r:
        t = r.tile_ids()[0]
    env = {**os.environ, "SHADOWMATCH_API_KEYS": "k", "SHADOWMATCH_RATE_LIMIT_PER_S": "0.01",
           "SHADOWMATCH_RATE_LIMIT_BURST": "6", "SHADOWMATCH_RATE_LIMIT_STORAGE": redis_url,
           "SHADOWMATCH_ACCESS_LOG": "false", "SHADOWMATCH_VERIFY": "off"}
    servers = []
    try:
        for _ in range(2):
            servers.append(start_server({"street": archive_path}, env=env))
        paths = ["/v1/datasets", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"]  # a route and the fast path
        got: list[httpx.Response] = []
        for i in range(10):
            srv = servers[i % 2]
            got.append(httpx.get(srv.url + paths[(i // 2) % 2], headers={"X-API-Key": "k"}, timeout=10))
    finally:
        for srv in servers:
            srv.stop()
    codes = [r.status_code for r in got]
    assert codes == [200] * 6 + [429] * 4, codes  # 6 in all, not 6 per replica
    assert [r.headers["ratelimit-remaining"] for r in got[:6]] == ["5", "4", "3", "2", "1", "0"]
    assert {r.headers["ratelimit-policy"] for r in got} == {"6;w=600"}
    for r in got[6:]:
        assert r.json()["error"] == "rate_limited"
        assert int(r.headers["retry-after"]) >= 1 and r.headers["retry-after"] == r.headers["ratelimit-reset"]


def test_without_shared_storage_each_process_counts_alone(make_settings: Any) -> None:
    """The default (token buckets in memory): two processes give a key twice the burst — why the storage exists."""
    apps = [create_app(make_settings(rate_limit_per_s=0.01, rate_limit_burst=3)) for _ in range(2)]
    codes = [call(apps[i % 2], "GET", "/v1/datasets").status_code for i in range(8)]
    assert codes == [200] * 6 + [429] * 2
