"""Fault drills: the client SDK against a hostile tile server (:class:`tests.support.hostile_tiles.HostileTiles`
over the real app, served by uvicorn on 127.0.0.1). Every mode ends in one of the SDK's errors (never a raw
httpx, Recursion or Overflow error, never a traceback), within a bounded time and a bounded memory, and no
region is recorded complete. The client runs in a fresh interpreter that reports its own peak RSS.

Before: a tile with ``Content-Length: 10 GB`` grew the client past 6.5 GB, an endless manifest reached 5 GB in
102 s; ``TooManyRedirects``, ``RecursionError`` and ``OverflowError`` escaped raw; tiles the manifest lists
answering 404 left a region recorded complete with 0 tiles."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shadowmatch.server.launch import ThreadedServer
from tests.support.hostile_tiles import HostileTiles

from .conftest import DATASET, REPO, Toy, make_settings

PEAK_RSS_MB = 300
TIME_S = 60.0
_PROBE = """
import json, sys, time
from shadowmatch.client import Client
url, cache, bbox = sys.argv[1], sys.argv[2], tuple(json.loads(sys.argv[3]))
t0 = time.monotonic()
out = {"error": None, "module": None, "message": None}
with Client(url, cache_dir=cache, timeout=30, max_workers=2) as c:
    try:
        r = c.download_region("toy", bbox, progress=False)
        out["n_fetched"], out["n_tiles"] = r.n_fetched, r.n_tiles
    except Exception as exc:
        out.update(error=type(exc).__name__, module=type(exc).__module__, message=str(exc)[:300])
    out["complete_regions"] = [reg.name for reg in c.regions() if reg.complete]
out["seconds"] = time.monotonic() - t0
out["peak_mb"] = [int(ln.split()[1]) / 1024 for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0]
print(json.dumps(out))
"""

EXPECTED = {  # mode: (error class, words of its message)
    "huge_tile": ("ProtocolError", "refused unread"),
    "endless_tile": ("ProtocolError", "grew past"),
    "endless_manifest": ("ProtocolError", "grew past"),
    "missing": ("ProtocolError", "listed in the tile manifest but answers 404"),
    "redirect": ("ProtocolError", "too many redirects"),
    "deep": ("ProtocolError", "nests too deep"),
    "overflow": ("ProtocolError", "the tile manifest is malformed"),
    "bomb": ("ProtocolError", "refused unread"),  # larger than the manifest's size_bytes: not even read
}


@pytest.fixture(scope="module")
def hostile(toy: Toy) -> Iterator[tuple[HostileTiles, str]]:
    from shadowmatch.server.app import create_app

    h = HostileTiles(create_app(make_settings(toy)))  # type: ignore[arg-type]
    with ThreadedServer(h) as srv:
        yield h, srv.url


def _download(url: str, cache: Path, bbox: tuple[float, ...]) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(REPO / p) for p in ("core", "client")))
    out = subprocess.run([sys.executable, "-c", _PROBE, url, str(cache), json.dumps(list(bbox))], env=env,
                         capture_output=True, text=True, timeout=3 * TIME_S)
    assert out.returncode == 0 and "Traceback" not in out.stderr, out.stderr[-3000:]
    got: dict[str, Any] = json.loads(out.stdout)
    return got


@pytest.mark.parametrize("mode", list(EXPECTED))
def test_a_hostile_server_gets_a_clear_error_bounded(hostile: tuple[HostileTiles, str], toy: Toy, tmp_path: Path,
                                                     mode: str) -> None:
    h, url = hostile
    h.mode = mode
    try:
        got = _download(url, tmp_path / "cache", toy.bbox)
    finally:
        h.mode = "good"
    print(f"{mode}: {got['error']} after {got['seconds']:.1f} s, peak RSS {got['peak_mb']:.0f} MB: {got['message']}")
    cls, words = EXPECTED[mode]
    assert got["error"] == cls and got["module"].startswith("shadowmatch."), got
    assert words in got["message"], got
    assert got["seconds"] <= TIME_S and got["peak_mb"] <= PEAK_RSS_MB, got
    assert got["complete_regions"] == [], got


def test_the_same_download_succeeds_when_the_server_behaves(hostile: tuple[HostileTiles, str], toy: Toy,
                                                            tmp_path: Path) -> None:
    h, url = hostile
    h.mode = "good"
    got = _download(url, tmp_path / "cache", toy.bbox)
    assert got["error"] is None and got["n_fetched"] == got["n_tiles"] > 0, got
    assert len(got["complete_regions"]) == 1


def test_a_tile_larger_than_its_manifest_size_is_refused(toy: Toy, tmp_path: Path) -> None:
    """The manifest's size_bytes is the cap of a tile's answer: a server sending more is refused."""
    import httpx

    from shadowmatch.client import Client, ProtocolError
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.tiling import TileId

    with ArchiveReader(toy.path) as r:
        t = r.tile_ids()[0]
        payload = r.get_payload(t) or b""

    def handler(request: httpx.Request) -> httpx.Response:
        return httpx.Response(200, content=payload + bytes(100_000))

    with Client("http://tiles.invalid", cache_dir=tmp_path / "c", transport=httpx.MockTransport(handler)) as c:
        flow = c._fetch_tile_flow(DATASET, TileId(*t), None, len(payload))
        with pytest.raises(ProtocolError, match="refused unread"):
            c._run(flow)


def test_offline_matching_on_a_cached_bomb_is_a_clear_error(live_server: Any, toy: Toy, epochs: list[Any],
                                                            tmp_path: Path) -> None:
    """A bomb that reached the cache (written there by an older client, or on the disk) is refused before it
    inflates, deleted, and offline matching says so (before: 2 GB, then ``ok=False`` with no error)."""
    import time

    from shadowmatch.client import Client, CorruptCacheError
    from shadowmatch.core.tiles.archive import etag_of
    from tests.support.bombs import make_bomb

    cache_dir = tmp_path / "cache"
    with Client(live_server.url, cache_dir=cache_dir) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        for t, e in c.cache.entries(DATASET).items():
            if e[0] == "present":
                p = c.cache.path_for(DATASET, t)
                bomb = make_bomb(p.read_bytes(), 2 << 30, "declared")
                p.write_bytes(bomb)  # as an older client stored it: indexed with its size and ETag
                c.cache.index.put_present(DATASET, t, etag_of(bomb), len(bomb), time.time())
        with pytest.raises(CorruptCacheError, match="failed verification and were deleted"):
            c.match(epochs, DATASET, offline=True)
        fix = c.match(epochs[0], DATASET)  # online: the deleted tiles are fetched again
        assert fix.ok


def test_a_bomb_tile_is_refused_by_the_download_check(hostile: tuple[HostileTiles, str], toy: Toy,
                                                      tmp_path: Path) -> None:
    """Without a manifest size to stop it (``fetch_tile``), the download check refuses the bomb from its frame
    header, fetching it twice, never inflating it (before: the client's check passed it)."""
    from shadowmatch.client import Client, IntegrityError
    from shadowmatch.core.tiles.archive import ArchiveReader

    with ArchiveReader(toy.path) as r:
        t = r.tile_ids()[0]
    h, url = hostile
    h.mode = "bomb"
    try:
        with Client(url, cache_dir=tmp_path / "cache") as c, pytest.raises(IntegrityError, match="refused before inflating"):
            c.fetch_tile(DATASET, t)
    finally:
        h.mode = "good"
