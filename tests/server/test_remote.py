"""Archives opened by URL (shadowmatch.server.remote) against a real nginx serving the file with Range, and
the failures a fleet meets: server down, 404, Range ignored, truncated answers, the file replaced mid-run.
Skipped when nginx is not installed (.ci/run installs it, and fails without it: $SHADOWMATCH_REQUIRE)."""

from __future__ import annotations

import os
import shutil
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from shadowmatch.core.errors import ArchiveError, ArchiveSourceError
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.server.launch import free_port, start_server
from shadowmatch.server.remote import BlockCache, FsspecSource, HttpRangeSource, is_url, open_source
from shadowmatch.server.settings import parse_archive_spec
from tests.support.nginx import Nginx, nginx_exe
from tests.support.tooling import need

from .conftest import make_test_archive


@pytest.fixture(scope="module")
def archives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("remote-src")
    return {
        "a": make_test_archive(d / "a.pmtiles", points_per_side=16, n_az=72, n_tiles_x=3, n_tiles_y=3, seed=1,
                               build_id="remote-a"),
        "b": make_test_archive(d / "b.pmtiles", points_per_side=16, n_az=72, n_tiles_x=3, n_tiles_y=3, seed=2,
                               build_id="remote-b"),
    }


@pytest.fixture()
def served(tmp_path: Path, archives: dict[str, Path]) -> Iterator[tuple[Nginx, Path]]:
    need("nginx", nginx_exe() is not None, "nginx is not installed (apt-get install nginx-light)")
    root = tmp_path / "www"
    root.mkdir()
    shutil.copy(archives["a"], root / "city.pmtiles")
    with Nginx(root) as ng:
        yield ng, root


def test_urls_are_told_from_paths() -> None:
    assert is_url("https://h/x.pmtiles") and is_url("s3://b/k") and not is_url("/data/x.pmtiles")
    assert parse_archive_spec("https://cdn.example.org/b/city-1.pmtiles?sig=a=b") == (
        "city-1", "https://cdn.example.org/b/city-1.pmtiles?sig=a=b")
    assert parse_archive_spec("hk=s3://bucket/k.pmtiles") == ("hk", "s3://bucket/k.pmtiles")
    with pytest.raises(ValueError, match="not valid"):
        parse_archive_spec("https://h/.pmtiles")


def test_reader_over_http_reads_what_the_file_holds(served: tuple[Nginx, Path], archives: dict[str, Path]) -> None:
    ng, _ = served
    src = HttpRangeSource(ng.file_url("city.pmtiles"), block_bytes=4096, cache_bytes=1 << 20)
    with ArchiveReader(archives["a"]) as local, ArchiveReader(src) as remote:
        assert remote.metadata == local.metadata and remote.tile_ids() == local.tile_ids()
        assert src.etag and src.size == archives["a"].stat().st_size
        for t in local.tile_ids():
            assert remote.get_payload(t) == local.get_payload(t)
        fetches = src.cache.fetches
        for t in local.tile_ids():  # all cached now: no more requests
            assert remote.get_payload(t) == local.get_payload(t)
        assert src.cache.fetches == fetches
        t = local.tile_ids()[4]
        a, b = remote.get_decoded(t), local.get_decoded(t)
        assert a is not None and b is not None
        assert (a.el_deg == b.el_deg).all()
    with pytest.raises(ArchiveError, match="closed"):
        src.read(0, 10)


def test_block_cache_is_bounded_and_fetches_gaps_once() -> None:
    data = bytes(range(256)) * 64  # 16 KiB
    calls: list[tuple[int, int]] = []

    def fetch(off: int, n: int) -> bytes:
        calls.append((off, n))
        return data[off : off + n]

    c = BlockCache(fetch, len(data), block_bytes=1024, cache_bytes=6144)
    assert c.read(100, 1500) == data[100:1600] and calls == [(0, 2048)]
    assert c.read(1024, 1024) == data[1024:2048] and len(calls) == 1
    assert c.read(2500, 100) == data[2500:2600] and calls[-1] == (2048, 1024)
    assert c.read(1500, 1200) == data[1500:2700] and len(calls) == 2  # blocks 1 and 2: cached
    assert c.read(15000, 1500) == data[15000:16384] and calls[-1] == (14336, 2048)  # clipped at the end
    for off in range(4096, 12288, 1024):
        assert c.read(off, 1000) == data[off : off + 1000]
        assert c.held_bytes <= 6144
    assert c.peek(100, 1500) is None  # evicted
    n = len(calls)
    assert c.read(0, 16384) == data and len(calls) == n + 1  # bigger than a quarter of the cache: straight through
    assert c.peek(10**6, 1) is None


def test_errors_are_clear_archive_errors(served: tuple[Nginx, Path], tmp_path: Path) -> None:
    ng, root = served
    with pytest.raises(ArchiveSourceError, match=r"HTTP 404"):
        HttpRangeSource(ng.file_url("nope.pmtiles"))
    with pytest.raises(ArchiveSourceError, match="ignored the Range request"):
        HttpRangeSource(ng.file_url("city.pmtiles", location="norange"))
    port = free_port()  # nothing listens there
    with pytest.raises(ArchiveSourceError, match=r"cannot read bytes 0\.\.65536 of http://127\.0\.0\.1:\d+/x\.pmtiles: "
                                                 r"Connection refused"):
        HttpRangeSource(f"http://127.0.0.1:{port}/x.pmtiles")
    (root / "junk.pmtiles").write_bytes(b"not an archive at all" * 10)
    with pytest.raises(ArchiveError, match="not a PMTiles archive"):
        ArchiveReader(HttpRangeSource(ng.file_url("junk.pmtiles")))
    (root / "empty.pmtiles").write_bytes(b"")
    with pytest.raises(ArchiveError, match="empty"):
        HttpRangeSource(ng.file_url("empty.pmtiles"))
    with pytest.raises(ArchiveError, match="expected http"):
        HttpRangeSource("ftp://h/x")


def test_a_file_replaced_mid_run_is_refused(served: tuple[Nginx, Path], archives: dict[str, Path]) -> None:
    ng, root = served
    src = HttpRangeSource(ng.file_url("city.pmtiles"), block_bytes=1024, cache_bytes=1 << 20)
    with ArchiveReader(src) as r:
        ids = r.tile_ids()
        assert r.get_payload(ids[0])
        tmp = root / "city.pmtiles.new"
        shutil.copy(archives["b"], tmp)
        os.utime(tmp, (1, 1))  # another mtime: another ETag, whatever the sizes
        os.replace(tmp, root / "city.pmtiles")
        with pytest.raises(ArchiveSourceError, match="changed on the server since it was opened"):
            r.get_payload(ids[-1])


def _truncating_server(body_bytes: int) -> tuple[int, threading.Event]:
    """An HTTP server on 127.0.0.1 that answers every request 206 with a Content-Length of ``body_bytes``
    and sends ten bytes fewer before closing (a proxy cut off mid-answer)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    stop = threading.Event()

    def run() -> None:
        srv.settimeout(0.2)
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
            except TimeoutError:
                continue
            with conn:
                conn.recv(65536)
                conn.sendall(b"HTTP/1.1 206 Partial Content\r\nContent-Range: bytes 0-%d/%d\r\n"
                             b"Content-Length: %d\r\nETag: \"x\"\r\n\r\n" % (body_bytes - 1, 10 * body_bytes, body_bytes)
                             + b"P" * (body_bytes - 10))
        srv.close()

    threading.Thread(target=run, daemon=True).start()
    return int(srv.getsockname()[1]), stop


def test_a_truncated_answer_is_an_archive_error() -> None:
    port, stop = _truncating_server(4096)
    try:
        with pytest.raises(ArchiveSourceError, match="truncated"):
            HttpRangeSource(f"http://127.0.0.1:{port}/x.pmtiles", block_bytes=4096)
    finally:
        stop.set()


def test_fsspec_urls_read_through_the_same_cache(archives: dict[str, Path]) -> None:
    fsspec = pytest.importorskip("fsspec")
    fs = fsspec.filesystem("memory")
    fs.pipe("/shadowmatch-test/a.pmtiles", archives["a"].read_bytes())
    try:
        src = open_source("memory://shadowmatch-test/a.pmtiles", block_bytes=2048)
        assert isinstance(src, FsspecSource)
        with ArchiveReader(src) as remote, ArchiveReader(archives["a"]) as local:
            assert [remote.get_payload(t) for t in local.tile_ids()] == [local.get_payload(t) for t in local.tile_ids()]
        with pytest.raises(ArchiveSourceError, match="does not exist"):
            open_source("memory://shadowmatch-test/missing.pmtiles")
    finally:
        fs.rm("/shadowmatch-test", recursive=True)


def test_serve_by_url_answers_like_the_file_and_503_when_the_source_fails(
        served: tuple[Nginx, Path], archives: dict[str, Path]) -> None:
    ng, root = served
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update(SHADOWMATCH_VERIFY="off", SHADOWMATCH_REMOTE_BLOCK_KIB="1", SHADOWMATCH_REMOTE_CACHE_MB="0.01")
    with ArchiveReader(archives["a"]) as local:
        ids = local.tile_ids()
        payloads = {t: local.get_payload(t) for t in ids}
        bounds = local.metadata["bounds"]
    sp = start_server({"city": ng.file_url("city.pmtiles")}, env=env, serve_args=["--log-format", "text"])
    try:
        with httpx.Client(base_url=sp.url, timeout=30) as c:
            for t in ids:
                r = c.get(f"/v1/datasets/city/tiles/{t.z}/{t.x}/{t.y}")
                assert r.status_code == 200 and r.content == payloads[t]
            m = c.get("/v1/datasets/city/tiles", params={"bbox": ",".join(map(str, bounds))})
            assert m.status_code == 200 and m.json()["n_tiles"] == len(ids)
            lon, lat = (bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2
            epoch = {"utc": "2021-05-19T02:30:00Z", "fix": {"lat_deg": lat, "lon_deg": lon, "accuracy_m": 10},
                     "satellites": [{"constellation": "G", "prn": i + 1, "az_deg": i * 40.0, "el_deg": 20.0 + i * 5,
                                     "cn0_dbhz": 40.0, "tracked": i % 2 == 0} for i in range(9)]}
            r = c.post("/v1/match", json={"dataset": "city", "epoch": epoch, "config": {"radius_m": 15}})
            assert r.status_code == 200 and r.json()["ok"], r.text
            # the file is replaced under the running server: tiles not in the block cache are refused, clearly
            tmp = root / "city.pmtiles.new"
            shutil.copy(archives["b"], tmp)
            os.utime(tmp, (1, 1))
            os.replace(tmp, root / "city.pmtiles")
            statuses = set()
            for t in ids:
                r = c.get(f"/v1/datasets/city/tiles/{t.z}/{t.x}/{t.y}")
                statuses.add(r.status_code)
                if r.status_code != 200:
                    assert r.status_code == 503 and r.json()["error"] == "archive_unavailable", r.text
                    assert "changed on the server" in r.json()["message"]
                else:
                    assert r.content == payloads[t]  # only what was fetched before the change
            assert 503 in statuses
            # the archive's server goes away: 503 too, and the service itself stays up
            ng.stop()
            r = c.get(f"/v1/datasets/city/tiles/{ids[0].z}/{ids[0].x}/{ids[0].y}")
            assert r.status_code in (200, 503)
            r = c.post("/v1/match", json={"dataset": "city", "epoch": epoch, "config": {"radius_m": 15}})
            assert r.status_code in (200, 503), r.text
            assert c.get("/healthz").status_code == 200
        log = sp.log_tail(100_000)
    finally:
        sp.stop()
    assert "archive unavailable" in log and "Traceback" not in log, log[-2000:]


def test_serve_exits_with_the_reason_when_the_url_fails(served: tuple[Nginx, Path]) -> None:
    import subprocess
    import sys

    ng, _ = served
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    out = subprocess.run([sys.executable, "-m", "shadowmatch.cli", "serve", f"city={ng.file_url('gone.pmtiles')}",
                          "--port", str(free_port())], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode != 0
    assert "HTTP 404" in out.stderr and "Traceback" not in out.stderr, out.stderr
