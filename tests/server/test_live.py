"""Against a real server: uvicorn on 127.0.0.1 on a free port, spoken to over HTTP with httpx."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.server.app import create_app
from shadowmatch.server.launch import ServerStartError, free_port, wait_ready
from shadowmatch.server.settings import Settings

from .test_app import epoch_json, nmea_log


@pytest.fixture
def server(live_server: Any, fine_archive_path: Path, archive_path: Path) -> Any:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}", f"street={archive_path}"], access_log=False,
                              max_manifest_tiles=16, max_body_bytes=64 * 1024))
    return live_server(app)


def raw_get(port: int, target: str) -> tuple[int, bytes]:
    """Send a request line exactly as given (no client-side path normalisation)."""
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
        s.sendall(f"GET {target} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return int(head.split()[1]), body


def test_tiles_etag_304_and_manifest(server: Any, fine_archive_path: Path) -> None:
    with ArchiveReader(fine_archive_path) as r:
        tiles = {t: bytes(r.get_payload(t) or b"") for t in r.tile_ids()}
        b = r.metadata["bounds"]
    with httpx.Client(base_url=server.url) as c:
        tj = c.get("/v1/datasets/fine").json()
        assert tj["tiles"][0].startswith(server.url)
        m = c.get("/v1/datasets/fine/tiles", params={"bbox": f"{b[0]},{b[1]},{b[2]},{b[3]}"}).json()
        assert m["n_tiles"] == len(tiles)
        total = 0
        for entry in m["tiles"]:
            res = c.get(entry["url"])  # the URL as the manifest gives it, ?v= included
            assert res.status_code == 200
            key = next(t for t in tiles if (t.z, t.x, t.y) == (entry["z"], entry["x"], entry["y"]))
            assert res.content == tiles[key]
            assert res.headers["etag"] == entry["etag"] == etag_of(tiles[key])
            assert int(res.headers["content-length"]) == entry["size_bytes"]
            assert "immutable" in res.headers["cache-control"]
            assert "content-encoding" not in res.headers
            again = c.get(entry["url"], headers={"If-None-Match": res.headers["etag"]})
            assert again.status_code == 304 and again.content == b""
            total += len(res.content)
        assert total == m["total_bytes"]
        r = c.get("/v1/datasets/fine/tiles", params={"bbox": "114.0,22.0,114.5,22.5"})
        assert r.status_code == 400 and "more than the limit of 16" in r.json()["message"]
        r = c.get("/v1/datasets/fine/tiles/19/0/0")
        assert r.status_code == 404 and r.json()["error"] == "not_found"


def test_match_and_batch_over_http(server: Any) -> None:
    with httpx.Client(base_url=server.url, timeout=30) as c:
        r = c.post("/v1/match", json={"dataset": "fine", "epoch": epoch_json()})
        assert r.status_code == 200, r.text
        assert r.json()["ok"] is True
        r = c.post("/v1/match?dataset=fine", json={"epoch": epoch_json(n_sat=3, satellites=[
            {"constellation": "G", "prn": 1, "az_deg": 10, "el_deg": 500, "tracked": True}])})
        assert r.status_code == 422 and r.json()["errors"][0]["field"] == "epoch.satellites[0].el_deg"
        r = c.post("/v1/match/batch?dataset=fine", content=nmea_log(4), headers={"content-type": "text/plain"})
        assert r.status_code == 200 and r.json()["n_epochs"] == 4


def test_path_traversal_over_the_wire(server: Any, archive_path: Path) -> None:
    for target in (
        "/v1/datasets/../../etc/passwd",
        "/v1/datasets/%2e%2e%2f%2e%2e%2fetc%2fpasswd/tiles/19/0/0",
        "/v1/datasets/..%2F..%2Fetc%2Fpasswd",
        f"/v1/datasets/{archive_path}/tiles/19/0/0",
        "/v1/datasets/fine/tiles/19/0/0/../../../../../etc/passwd",
        "/v1/datasets/street.pmtiles/tiles/19/0/0",
        "/../../../../etc/passwd",
    ):
        status, body = raw_get(server.port, target)
        assert status in (400, 404, 422), (target, status)
        assert b"root:" not in body


def test_body_limit_over_http(server: Any) -> None:
    with httpx.Client(base_url=server.url) as c:
        big = json.dumps({"epoch": epoch_json(199), "pad": "x" * 70_000})
        r = c.post("/v1/match?dataset=fine", content=big, headers={"content-type": "application/json"})
        assert r.status_code == 413 and r.json()["error"] == "payload_too_large"

        def gen():  # type: ignore[no-untyped-def]
            for _ in range(100):
                yield b"x" * 1024

        r = c.post("/v1/match/batch?dataset=fine", content=gen(), headers={"content-type": "text/plain"})
        assert r.status_code == 413


def test_auth_and_rate_limit_over_http(live_server: Any, archive_path: Path) -> None:
    app = create_app(Settings(archives=[str(archive_path)], api_keys=["alpha", "beta"], rate_limit_per_s=0.5,
                              rate_limit_burst=3, access_log=False))
    srv = live_server(app)
    with httpx.Client(base_url=srv.url) as c:
        assert c.get("/v1/datasets").status_code == 401
        assert c.get("/v1/datasets", headers={"X-API-Key": "alphaX"}).status_code == 403
        codes = [c.get("/v1/datasets", headers={"X-API-Key": "alpha"}).status_code for _ in range(4)]
        assert codes == [200, 200, 200, 429]
        r = c.get("/v1/datasets", headers={"X-API-Key": "alpha"})
        assert r.status_code == 429 and 1 <= int(r.headers["retry-after"]) <= 2
        assert c.get("/v1/datasets", headers={"X-API-Key": "beta"}).status_code == 200
        assert c.get("/healthz").status_code == 200
        text = c.get("/metrics").text
        assert "shadowmatch_rate_limited_total 2.0" in text
        assert 'route="/v1/datasets",status="429"} 2.0' in text
        assert 'route="/v1/datasets",status="401"} 1.0' in text


def test_long_batch_leaves_health_responsive(live_server: Any, fine_archive_path: Path) -> None:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}"], access_log=False))
    srv = live_server(app)
    eps = [epoch_json(30, utc=f"2021-05-19T{2 + i // 3600:02d}:{i // 60 % 60:02d}:{i % 60:02d}Z") for i in range(800)]
    body = json.dumps({"epochs": eps, "config": {"radius_m": 40}})
    result: dict[str, Any] = {}

    def batch() -> None:
        t0 = time.perf_counter()
        with httpx.Client(base_url=srv.url, timeout=120) as c:
            r = c.post("/v1/match/batch", content=body, headers={"content-type": "application/json"})
        result["status"] = r.status_code
        result["s"] = time.perf_counter() - t0

    th = threading.Thread(target=batch)
    th.start()
    lat = []
    with httpx.Client(base_url=srv.url) as c:
        time.sleep(0.05)
        while th.is_alive() and len(lat) < 50:
            t0 = time.perf_counter()
            assert c.get("/healthz").status_code == 200
            lat.append(time.perf_counter() - t0)
            time.sleep(0.02)
    th.join()
    assert result["status"] == 200
    assert lat, "the batch finished before any health check: make it longer"
    # the loop is free while matching runs in a thread (the GIL is shared, and the test machines are too, so
    # the SLO is on the 90th percentile; no check may hang)
    assert float(np.percentile(lat, 90)) < 0.5 and max(lat) < 5.0, (sorted(lat)[-5:], result["s"])


def _wait_http(url: str, proc: subprocess.Popen[bytes], timeout_s: float = 30) -> httpx.Response:
    """The first answer of ``url`` (any status); fails if ``proc`` exits or nothing answers in time."""
    try:
        return wait_ready(url, proc=proc, timeout_s=timeout_s, accept=lambda _status: True,
                          describe=lambda: f": {proc.stderr.read().decode() if proc.stderr else ''}")
    except ServerStartError as exc:
        raise AssertionError(str(exc)) from None


@pytest.mark.slow
def test_cli_serve_with_two_workers(archive_path: Path, tmp_path: Path) -> None:
    port = free_port()
    keyfile = tmp_path / "keys.txt"
    keyfile.write_text("# keys\nkey-one\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    cmd = [sys.executable, "-m", "shadowmatch.cli", "serve", f"st={archive_path}", "--port", str(port),
           "--workers", "2", "--api-key-file", str(keyfile), "--log-format", "json"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert _wait_http(f"http://127.0.0.1:{port}/healthz", proc).status_code == 200
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
            assert c.get("/v1/datasets").status_code == 401
            r = c.get("/v1/datasets", headers={"X-API-Key": "key-one"})
            assert r.status_code == 200 and r.json()["datasets"][0]["id"] == "st"
            assert c.get("/readyz").json()["status"] == "ready"
    finally:
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    lines = [ln for ln in err.decode().splitlines() if ln.startswith("{")]
    assert lines and all("key-one" not in ln for ln in err.decode().splitlines())
    access = [json.loads(ln) for ln in lines if '"shadowmatch.server.access"' in ln]
    assert access and all("request_id" in a and "status" in a for a in access)


def test_cli_serve_errors(tmp_path: Path) -> None:
    from shadowmatch.cli import main

    assert main(["serve", str(tmp_path / "missing.pmtiles")]) == 1
    env_backup = os.environ.pop("SHADOWMATCH_ARCHIVES", None)
    try:
        assert main(["serve"]) == 1
    finally:
        if env_backup is not None:
            os.environ["SHADOWMATCH_ARCHIVES"] = env_backup


@pytest.mark.slow
def test_cli_serve_on_granian(archive_path: Path) -> None:
    """The same app on granian's HTTP stack (optional dependency): same tiles, headers and errors."""
    pytest.importorskip("granian")
    port = free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    cmd = [sys.executable, "-m", "shadowmatch.cli", "serve", f"st={archive_path}", "--port", str(port),
           "--server", "granian", "--workers", "1", "--log-format", "json"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert _wait_http(f"http://127.0.0.1:{port}/healthz", proc).status_code == 200
        with ArchiveReader(archive_path) as r:
            t = r.tile_ids()[0]
            payload = bytes(r.get_payload(t) or b"")
        with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
            res = c.get(f"/v1/datasets/st/tiles/{t.z}/{t.x}/{t.y}")
            assert res.status_code == 200 and res.content == payload
            assert res.headers["etag"] == etag_of(payload) and "content-encoding" not in res.headers
            assert c.get(f"/v1/datasets/st/tiles/{t.z}/{t.x}/{t.y}",
                         headers={"If-None-Match": res.headers["etag"]}).status_code == 304
            assert c.get("/v1/datasets/st/tiles/19/0/0").json()["error"] == "not_found"
            r = c.post("/v1/match", json={"epoch": epoch_json()})
            assert r.status_code == 200 and "ok" in r.json()
            assert c.get("/readyz").json()["status"] == "ready"
    finally:
        proc.terminate()
        try:
            proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
