"""Fault drills: a real ``shadowmatch serve`` reading its archive by URL from a hostile origin
(:class:`tests.support.hostile_origin.HostileOrigin`: short, huge, endless, flipped, dripping and HTML answers).

The URL carries credentials and a presigned query string. Whatever the origin does, every tile and match is
answered 503 ``archive_unavailable`` within the remote deadline (never a 200 for corrupt bytes: a CDN would keep
it a day), the server stays small, ``/readyz`` says it is not ready, and no secret appears in an answer or in
the log, where each failure is one line, not one per request. Before: a 40 KB range answered with
``Content-Length: 10000000000`` was read to 6 GB, the server OOM-killed; 46 of 47 flipped tiles were served
200; a dripping origin held requests over 60 s against a 5 s timeout; the secrets were in every 503."""

from __future__ import annotations

import base64
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.datasets import FAILURE_MEMORY_S
from shadowmatch.server.launch import ServerProcess, start_server
from tests.support.hostile_origin import HostileOrigin

from .conftest import make_test_archive

USER, PASSWORD, SIGNATURE = "tileuser", "hunter2-pa55w0rd", "d3adbeefc4fe0123s1gnature"
SECRETS = (PASSWORD, SIGNATURE, "AKIDEXAMPLE99")
TIMEOUT_S = 2.0
PEAK_RSS_MB = 500


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_test_archive(tmp_path_factory.mktemp("hostile") / "city.pmtiles", points_per_side=16, n_az=72,
                             n_tiles_x=3, n_tiles_y=3, seed=4, build_id="hostile-1")


@pytest.fixture(scope="module")
def origin(archive: Path) -> Iterator[HostileOrigin]:
    with HostileOrigin(archive, drip_s=0.3) as o:
        yield o


@pytest.fixture(scope="module")
def server(origin: HostileOrigin, tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    url = (origin.url.replace("http://", f"http://{USER}:{PASSWORD}@")
           + f"?X-Amz-Credential=AKIDEXAMPLE99&X-Amz-Signature={SIGNATURE}")
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update(SHADOWMATCH_VERIFY="off", SHADOWMATCH_REMOTE_CACHE_MB="0", SHADOWMATCH_REMOTE_BLOCK_KIB="1",
               SHADOWMATCH_REMOTE_TIMEOUT_S=str(TIMEOUT_S),
               SHADOWMATCH_LOG_FORMAT="text")
    log = tmp_path_factory.mktemp("hostile-log") / "serve.log"
    sp = start_server({"city": url}, env=env, log_path=log)
    try:
        yield sp
    finally:
        sp.stop()


@pytest.fixture(scope="module")
def tiles(archive: Path) -> dict[str, Any]:
    with ArchiveReader(archive) as r:
        ids = r.tile_ids()
        b = r.metadata["bounds"]
        return {"paths": [f"/v1/datasets/city/tiles/{t.z}/{t.x}/{t.y}" for t in ids],
                "payloads": {f"/v1/datasets/city/tiles/{t.z}/{t.x}/{t.y}": r.get_payload(t) for t in ids},
                "center": ((b[1] + b[3]) / 2, (b[0] + b[2]) / 2)}


def _epoch(lat: float, lon: float) -> dict[str, Any]:
    return {"utc": "2021-05-19T02:30:00Z", "fix": {"lat_deg": lat, "lon_deg": lon, "accuracy_m": 10},
            "satellites": [{"constellation": "G", "prn": i + 1, "az_deg": i * 40.0, "el_deg": 20.0 + i * 5,
                            "cn0_dbhz": 40.0, "tracked": i % 2 == 0} for i in range(9)]}


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


def _no_secret(text: str, where: str) -> None:
    for s in SECRETS:
        assert s not in text, f"{s!r} in {where}: {text[:500]}"


def test_the_archive_opens_and_serves_while_the_origin_behaves(server: ServerProcess, origin: HostileOrigin,
                                                                tiles: dict[str, Any]) -> None:
    origin.mode = "good"
    with httpx.Client(base_url=server.url, timeout=30) as c:
        p = tiles["paths"][-1]  # one tile only: a tile served is kept in memory (checked), and the drills need fetches
        r = c.get(p)
        assert r.status_code == 200 and r.content == tiles["payloads"][p]
        assert c.get("/readyz").status_code == 200
    assert origin.authorization == "Basic " + base64.b64encode(f"{USER}:{PASSWORD}".encode()).decode()


@pytest.mark.parametrize("mode", ["short", "huge", "endless", "flip", "drip", "html"])
def test_a_hostile_origin_gets_503s_bounded_in_time_and_memory(server: ServerProcess, origin: HostileOrigin,
                                                               tiles: dict[str, Any], mode: str) -> None:
    origin.mode = "good"
    assert httpx.get(f"{server.url}/readyz", timeout=30).status_code == 200  # the last drill's failure is over
    time.sleep(FAILURE_MEMORY_S)  # and no tile answers with its failure any more
    log_before = len(server.log_tail(10**7))
    origin.mode = mode
    paths = tiles["paths"][:2] if mode == "drip" else tiles["paths"][:-1]
    lat, lon = tiles["center"]
    slowest = 0.0
    try:
        with httpx.Client(base_url=server.url, timeout=60) as c:
            for p in paths:
                t0 = time.monotonic()
                r = c.get(p)
                took = time.monotonic() - t0
                slowest = max(slowest, took)
                assert r.status_code == 503, (p, r.status_code, r.content[:200])
                assert r.json()["error"] == "archive_unavailable", r.text
                _no_secret(r.text, f"the answer to GET {p}")
                # each fetch is bounded by the deadline; a corrupt tile is fetched twice
                assert took <= 2 * TIMEOUT_S + 3.0, (mode, took)
            t0 = time.monotonic()
            r = c.post("/v1/match", json={"dataset": "city", "epoch": _epoch(lat, lon), "config": {"radius_m": 15}})
            assert r.status_code == 503 and r.json()["error"] == "archive_unavailable", r.text
            _no_secret(r.text, "the answer to POST /v1/match")
            assert time.monotonic() - t0 <= 30.0
            ready = c.get("/readyz")
            if mode != "flip":  # a flipping origin answers the probe in time: its tiles fail their CRC instead
                assert ready.status_code == 503 and "archive unavailable" in ready.json()["message"], ready.text
            _no_secret(ready.text, "/readyz")
            assert c.get("/healthz").status_code == 200
    finally:
        origin.mode = "good"
    peak = _peak_rss_mb(server.proc.pid)
    print(f"{mode}: {len(paths)} tiles 503, the slowest in {slowest:.2f} s; peak RSS of the server {peak:.0f} MB; "
          f"the origin sent {origin.bytes_sent / 2**20:.1f} MiB so far")
    assert peak <= PEAK_RSS_MB, peak
    log = server.log_tail(10**7)[log_before:]
    _no_secret(log, "the server's log")
    assert "Traceback" not in log, log[-3000:]
    n_lines = log.count("archive unavailable")
    assert 1 <= n_lines <= 2, (n_lines, log[-3000:])  # once (and the readiness probe's), not once per request


def test_the_archive_serves_again_when_the_origin_recovers(server: ServerProcess, origin: HostileOrigin,
                                                           tiles: dict[str, Any]) -> None:
    origin.mode = "good"
    time.sleep(FAILURE_MEMORY_S)  # a tile that failed answers with that failure for this long
    with httpx.Client(base_url=server.url, timeout=30) as c:
        for p in tiles["paths"]:
            r = c.get(p)
            assert r.status_code == 200 and r.content == tiles["payloads"][p]
        assert c.get("/readyz").status_code == 200
    assert "reads succeed again" in server.log_tail(10**6)
