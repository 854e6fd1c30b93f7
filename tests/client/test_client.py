"""The client SDK against a real server (uvicorn on 127.0.0.1) and in process (ASGITransport)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from shadowmatch.client import (
    AsyncClient,
    AuthError,
    CacheError,
    Client,
    ConnectError,
    CorruptCacheError,
    MissingTilesError,
    RetryPolicy,
    TileCache,
)
from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.core.tiles.tileformat import verify_tile
from shadowmatch.core.tiles.tiling import TileId

from .conftest import API_KEY, DATASET, REPO, Toy, simulate_epoch

FAST = RetryPolicy(max_attempts=3, backoff_s=0.001, backoff_max_s=0.002)


def _cached_files(root: Path) -> list[Path]:
    return sorted((root / DATASET).rglob("*.smt")) if (root / DATASET).exists() else []


def _no_network(request: httpx.Request) -> httpx.Response:
    raise AssertionError(f"offline matching touched the network: {request.method} {request.url}")


# --- region download -------------------------------------------------------------------------------

def test_download_region_live(live_server, toy: Toy, tmp_path: Path) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        assert [d["id"] for d in c.datasets()] == [DATASET]
        r = c.download_region(DATASET, toy.bbox, progress=False)
        with ArchiveReader(toy.path) as ar:
            expected = [t for t in ar.scheme.tiles_for_bbox(*toy.bbox) if t in ar]
        assert r.n_tiles == len(expected) > 4
        assert r.n_fetched == r.n_tiles and r.n_skipped == 0
        files = _cached_files(tmp_path)
        assert len(files) == r.n_tiles
        assert r.bytes_fetched == r.total_bytes == sum(p.stat().st_size for p in files)
        with ArchiveReader(toy.path) as ar:  # byte for byte what the archive holds
            for p in files:
                z, x, y = int(p.parts[-3]), int(p.parts[-2]), int(p.stem)
                assert p.read_bytes() == ar.get_payload(TileId(z, x, y))
        [reg] = c.regions()
        assert reg.complete and reg.n_cached == r.n_tiles and reg.bytes == r.total_bytes
        # a rerun fetches nothing
        r2 = c.download_region(DATASET, toy.bbox, progress=False)
        assert r2.n_fetched == 0 and r2.n_skipped == r.n_tiles


def test_download_says_how_much_it_will_fetch(live_server, toy: Toy, tmp_path: Path, capsys) -> None:
    seen: list[tuple[int, int, int, int]] = []
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=True)
        err = capsys.readouterr().err
        assert "fetching" in err and "kB" in err
        c.evict(dataset=DATASET)
        c.download_region(DATASET, toy.bbox, progress=lambda *a: seen.append(a))
    assert seen[-1][0] == seen[-1][1] and seen[-1][2] == seen[-1][3] > 0


class FailAfter(httpx.BaseTransport):
    """Passes requests to a real transport; tile requests after the first ``k`` fail to connect."""

    def __init__(self, k: int) -> None:
        self.inner = httpx.HTTPTransport()
        self.k = k
        self.tiles_ok = 0

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        if "/tiles/" in request.url.path:
            if self.tiles_ok >= self.k:
                raise httpx.ConnectError("simulated network loss", request=request)
            self.tiles_ok += 1
        return self.inner.handle_request(request)


def test_resume_after_network_loss(live_server, toy: Toy, tmp_path: Path) -> None:
    k = 5
    with Client(live_server.url, cache_dir=tmp_path, transport=FailAfter(k), retry=FAST, max_workers=1) as c:
        with pytest.raises(ConnectError):
            c.download_region(DATASET, toy.bbox, progress=False)
    assert len(_cached_files(tmp_path)) == k
    with Client(live_server.url, cache_dir=tmp_path) as c:
        r = c.download_region(DATASET, toy.bbox, progress=False)
    assert r.n_skipped == k and r.n_fetched == r.n_tiles - k
    assert len(_cached_files(tmp_path)) == r.n_tiles


_SLOW_DOWNLOAD = """
import sys, time
from shadowmatch.client import Client
url, cache, *bbox = sys.argv[1:]
with Client(url, cache_dir=cache, max_workers=1) as c:
    c.download_region("toy", [float(v) for v in bbox], progress=lambda *a: time.sleep(0.3))
"""


@pytest.mark.slow
def test_resume_after_kill(live_server, toy: Toy, tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(REPO / p) for p in ("client", "server", "worker")))
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_DOWNLOAD, live_server.url, str(tmp_path),
                             *(repr(v) for v in toy.bbox)], env=env)
    deadline = time.monotonic() + 60
    while len(_cached_files(tmp_path)) < 3 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    files = _cached_files(tmp_path)
    assert 3 <= len(files) < toy.n_tiles, "the download was not killed mid-way"
    for p in files:  # no half-written file is visible under a tile's name
        verify_tile(p.read_bytes())
    with TileCache(tmp_path) as cache:
        indexed = [t for t, e in cache.entries(DATASET).items() if e[0] == "present"]
    with Client(live_server.url, cache_dir=tmp_path) as c:
        r = c.download_region(DATASET, toy.bbox, progress=False)
    assert r.n_skipped == len(indexed) >= 2
    assert r.n_fetched == r.n_tiles - len(indexed)
    assert len(_cached_files(tmp_path)) == r.n_tiles


def test_changed_tiles_are_refetched(live_server, toy: Toy, tmp_path: Path) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        # pretend one cached tile is an older version: the manifest's ETag differs from the index's
        t = sorted(c.cache.entries(DATASET))[0]
        c.cache._exec("UPDATE tiles SET etag='\"old\"' WHERE dataset=? AND z=? AND x=? AND y=?", (DATASET, *t))
        r = c.download_region(DATASET, toy.bbox, progress=False)
        assert r.fetched == [t]


# --- the cache -------------------------------------------------------------------------------------

@pytest.mark.parametrize("damage", ["flip", "truncate", "garbage"])
def test_corrupt_cache_file_is_deleted_and_refetched(live_server, toy: Toy, tmp_path: Path, damage: str) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        p = _cached_files(tmp_path)[3]
        tile = TileId(int(p.parts[-3]), int(p.parts[-2]), int(p.stem))
        b = bytearray(p.read_bytes())
        if damage == "flip":
            b[len(b) // 2] ^= 0x40
        elif damage == "truncate":
            b = b[: len(b) // 3]
        else:
            b = bytearray(b"not a tile at all")
        p.write_bytes(bytes(b))
        with pytest.raises(CorruptCacheError, match="failed verification"):
            c.cache.get_payload(DATASET, tile)
        assert not p.exists() and c.cache.entry(DATASET, tile) is None
        r = c.download_region(DATASET, toy.bbox, progress=False)
        assert r.fetched == [tile] and p.exists()
        assert c.cache.get_payload(DATASET, tile) is not None


def test_corrupt_file_found_by_a_rerun(live_server, toy: Toy, tmp_path: Path) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        p = _cached_files(tmp_path)[0]
        b = bytearray(p.read_bytes())
        b[-1] ^= 1  # same size, wrong bytes: only reading it tells
        p.write_bytes(bytes(b))
        r = c.download_region(DATASET, toy.bbox, progress=False)
        assert len(r.fetched) == 1 and p.read_bytes() != bytes(b)


def test_atomic_write_leaves_nothing_on_failure(tmp_path: Path, toy: Toy, monkeypatch) -> None:
    with ArchiveReader(toy.path) as ar:
        tile = ar.tile_ids()[0]
        payload = ar.get_payload(tile)
        meta = {"zoom": ar.scheme.zoom, "points_per_side": ar.scheme.points_per_side}
    with TileCache(tmp_path) as cache:
        cache.set_dataset_info(DATASET, meta)

        def boom(*a: object) -> None:
            raise OSError(28, "No space left on device")

        monkeypatch.setattr(os, "replace", boom)
        with pytest.raises(CacheError, match="No space left"):
            cache.put(DATASET, tile, payload)
        monkeypatch.undo()
        assert not cache.path_for(DATASET, tile).exists()
        assert cache.entry(DATASET, tile) is None
        assert list((tmp_path / "tmp").iterdir()) == []
        with pytest.raises(CacheError, match="ETag"):
            cache.put(DATASET, tile, payload, etag='"0000"')
        cache.put(DATASET, tile, payload, etag=etag_of(payload))
        assert cache.get_payload(DATASET, tile) == payload


def test_byte_budget_evicts_least_recently_used(tmp_path: Path, toy: Toy) -> None:
    with ArchiveReader(toy.path) as ar:
        items = list(ar.iter_payloads())[:6]
        meta = {"zoom": ar.scheme.zoom, "points_per_side": ar.scheme.points_per_side}
    budget = sum(len(p) for _, p in items[:4])
    with TileCache(tmp_path, max_bytes=budget) as cache:
        cache.set_dataset_info(DATASET, meta)
        for i, (t, p) in enumerate(items[:4]):
            cache.put(DATASET, t, p)
            cache._exec("UPDATE tiles SET last_access=? WHERE dataset=? AND z=? AND x=? AND y=?", (1000.0 + i, DATASET, *t))
        cache.get_payload(DATASET, items[0][0])  # tile 0 is now the most recently used
        for t, p in items[4:]:
            cache.put(DATASET, t, p)
        cache.checkpoint()
        cache.max_bytes = budget + cache.index_bytes()  # the budget counts the index too
        freed = cache.enforce_budget()
        assert freed > 0 and cache.total_bytes() <= budget
        left = set(cache.entries(DATASET))
        assert items[0][0] in left and items[5][0] in left
        assert items[1][0] not in left  # the least recently used went first


def test_regions_and_evict(live_server, toy: Toy, tmp_path: Path) -> None:
    west = (toy.bbox[0], toy.bbox[1], (toy.bbox[0] + toy.bbox[2]) / 2, toy.bbox[3])
    with Client(live_server.url, cache_dir=tmp_path) as c:
        a = c.download_region(DATASET, west, progress=False, name="west")
        b = c.download_region(DATASET, toy.bbox, progress=False)
        assert {r.name for r in c.regions()} == {"west", b.region}
        assert b.n_skipped == a.n_tiles  # overlapping regions share tiles
        # evicting the big region keeps the tiles the west region still needs
        c.evict(b.region)
        assert [r.name for r in c.regions()] == ["west"]
        assert len(_cached_files(tmp_path)) == a.n_tiles
        with pytest.raises(CacheError, match="no cached region named"):
            c.evict("nope")
        assert c.evict(older_than=3600) == 0
        assert c.evict(older_than=0) > 0
        assert _cached_files(tmp_path) == []
        assert not c.regions()[0].complete


# --- matching --------------------------------------------------------------------------------------

def test_offline_match_never_touches_the_network(live_server, toy: Toy, tmp_path: Path, epochs) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
    with Client("http://127.0.0.1:9", cache_dir=tmp_path, transport=httpx.MockTransport(_no_network)) as c:
        from shadowmatch.core.match.matching import MatchConfig

        fix = c.match(epochs[0], DATASET, offline=True)
        assert fix.ok and fix.scheme == MatchConfig().scoring.scheme  # the core's default
        fixes = c.match(epochs, DATASET, offline=True, scheme="ss22", filter="grid")
        assert len(fixes) == len(epochs) and all(f.ok for f in fixes)
        assert {f.scheme for f in fixes} == {"ss22"} and {f.filter for f in fixes} == {"grid"}


def test_offline_match_names_missing_tiles(live_server, toy: Toy, tmp_path: Path, epochs) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.dataset(DATASET)  # metadata only, no tiles
        scheme = c.cache.scheme(DATASET)
    with Client("http://127.0.0.1:9", cache_dir=tmp_path, transport=httpx.MockTransport(_no_network)) as c:
        with pytest.raises(MissingTilesError) as ei:
            c.match(epochs[0], DATASET, offline=True)
        f = epochs[0].fix
        assert str(scheme.nearest_point(f.lon_deg, f.lat_deg)[0]) in ei.value.tiles
        assert ei.value.dataset == DATASET and "not in the cache" in str(ei.value)
        with pytest.raises(CacheError, match="not in the cache"):
            c.match(epochs[0], "other", offline=True)


def test_offline_match_with_one_tile_missing(live_server, toy: Toy, tmp_path: Path, epochs) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        f = epochs[0].fix
        tile = c.cache.scheme(DATASET).nearest_point(f.lon_deg, f.lat_deg)[0]
        c.cache.delete(DATASET, tile)
        with pytest.raises(MissingTilesError) as ei:
            c.match(epochs[0], DATASET, offline=True)
        assert ei.value.tiles == [str(tile)]
        # online, the missing tile is fetched and the match succeeds
        assert c.match(epochs[0], DATASET).ok
        assert c.cache.entry(DATASET, tile) is not None


@pytest.mark.parametrize("config", [{}, {"radius_m": 12.0}, {"radius_m": 8.0, "along_radius_m": 40.0},
                                    {"search": "street", "radius_m": 8.0, "along_radius_m": 40.0},
                                    {"search": "street", "radius_m": 45.0}])
def test_tiles_checked_before_matching_are_those_the_core_reads(toy: Toy, epochs, config: dict) -> None:
    """The tiles offline matching requires (from MatchConfig's search fields) are exactly the tiles the
    core's search reads: none missed (a late MissingTilesError), none extra (a needless refusal)."""
    from shadowmatch.client._ondevice import make_config, tiles_needed
    from shadowmatch.core.match.matching import match_epoch

    class Recording:
        def __init__(self, reader: ArchiveReader) -> None:
            self.reader, self.read = reader, set()
            self.scheme = reader.scheme

        def get_decoded(self, tile: TileId):
            self.read.add(tile)
            return self.reader.get_decoded(tile)

    cfg = make_config(config)
    with ArchiveReader(toy.path) as r:
        for e in epochs[:2]:
            src = Recording(r)
            match_epoch(e, src, cfg)
            assert set(tiles_needed(r.scheme, [e], cfg)) == src.read


def test_local_and_remote_give_the_same_fix(live_server, toy: Toy, tmp_path: Path, epochs) -> None:
    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        for scheme in ("ss33", "ss22", "prob"):
            local = c.match(epochs[1], DATASET, offline=True, scheme=scheme)
            remote = c.match_remote(epochs[1], DATASET, scheme=scheme)
            assert local.ok and remote.ok
            assert local.model_dump(exclude={"utc"}) == remote.model_dump(exclude={"utc"})
            assert local.lat_deg == pytest.approx(remote.lat_deg, abs=1e-10)
            assert local.lon_deg == pytest.approx(remote.lon_deg, abs=1e-10)
        local_b = c.match(epochs, DATASET, offline=True, filter="grid")
        remote_b = c.match_remote(epochs, DATASET, filter="grid")
        for a, b in zip(local_b, remote_b, strict=True):
            assert (a.lat_deg, a.lon_deg) == pytest.approx((b.lat_deg, b.lon_deg), abs=1e-10)


def test_match_finds_the_footpath(live_server, toy: Toy, tmp_path: Path) -> None:
    """Both footpaths: the fix lands on the right side of the street although the initial fix is 6 m off."""
    from shadowmatch.core.geodesy import geodetic_to_enu

    with Client(live_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)
        for side in (-1, 1):
            eps = [simulate_epoch(toy.path, side * 8.5, -20.0 + 8 * k, init_offset_en_m=(-side * 6.0, 3.0), seed=k)
                   for k in range(5)]
            fixes = c.match(eps, DATASET, offline=True)
            east = [float(geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, toy.lat_deg, toy.lon_deg, 0.0)[0]) for f in fixes]
            assert sum(1 for e in east if e * side > 0) >= 4, east


# --- auth, errors and retries ------------------------------------------------------------------------

def test_auth_live(live_server_auth, tmp_path: Path) -> None:
    with Client(live_server_auth.url, cache_dir=tmp_path) as c, pytest.raises(AuthError) as ei:
        c.datasets()
    assert ei.value.status_code == 401 and "API key" in str(ei.value)
    with Client(live_server_auth.url, cache_dir=tmp_path, api_key="wrong") as c, pytest.raises(AuthError) as ei:
        c.datasets()
    assert ei.value.status_code == 403
    with Client(live_server_auth.url, cache_dir=tmp_path, api_key=API_KEY) as c:
        assert c.datasets()[0]["id"] == DATASET


def test_auth_asgi(app_factory, tmp_path: Path) -> None:
    app = app_factory(api_keys=[API_KEY])

    async def go() -> None:
        async with AsyncClient("http://test", transport=httpx.ASGITransport(app), cache_dir=tmp_path) as c:
            with pytest.raises(AuthError) as ei:
                await c.dataset(DATASET)
            assert ei.value.status_code == 401
        async with AsyncClient("http://test", transport=httpx.ASGITransport(app), cache_dir=tmp_path,
                               api_key="nope") as c:
            with pytest.raises(AuthError) as ei:
                await c.datasets()
            assert ei.value.status_code == 403
        async with AsyncClient("http://test", transport=httpx.ASGITransport(app), cache_dir=tmp_path,
                               api_key=API_KEY) as c:
            assert (await c.dataset(DATASET))["id"] == DATASET

    asyncio.run(go())


def _scripted(responses: list[object], calls: list[httpx.Request]) -> httpx.MockTransport:
    def handler(request: httpx.Request) -> httpx.Response:
        calls.append(request)
        r = responses.pop(0)
        if isinstance(r, Exception):
            raise r
        return r  # type: ignore[return-value]

    return httpx.MockTransport(handler)


OK = {"datasets": [{"id": DATASET}]}


def test_retry_on_503_then_ok(tmp_path: Path) -> None:
    calls: list[httpx.Request] = []
    t = _scripted([httpx.Response(503, json={"message": "busy"}), httpx.Response(502), httpx.Response(200, json=OK)],
                  calls)
    with Client("http://x", cache_dir=tmp_path, transport=t, retry=FAST) as c:
        assert c.datasets() == OK["datasets"]
    assert len(calls) == 3


def test_retry_gives_up_on_5xx(tmp_path: Path) -> None:
    from shadowmatch.client import ServerError

    calls: list[httpx.Request] = []
    t = _scripted([httpx.Response(500, json={"message": "bug"})] * 3, calls)
    with Client("http://x", cache_dir=tmp_path, transport=t, retry=FAST) as c, pytest.raises(ServerError) as ei:
        c.datasets()
    assert len(calls) == 3 and ei.value.status_code == 500 and "bug" in str(ei.value)


def test_no_retry_on_4xx(tmp_path: Path) -> None:
    from shadowmatch.client import BadRequestError, NotFoundError

    calls: list[httpx.Request] = []
    t = _scripted([httpx.Response(400, json={"error": "bad_request", "message": "bad bbox"}),
                   httpx.Response(404, json={"message": "no dataset 'x'"})], calls)
    with Client("http://x", cache_dir=tmp_path, transport=t, retry=FAST) as c:
        with pytest.raises(BadRequestError, match="bad bbox"):
            c.datasets()
        with pytest.raises(NotFoundError):
            c.datasets()
    assert len(calls) == 2


def test_429_honours_retry_after(tmp_path: Path, monkeypatch) -> None:
    from shadowmatch.client import RateLimitError, _sync

    slept: list[float] = []
    monkeypatch.setattr(_sync.time, "sleep", lambda s: slept.append(s))
    calls: list[httpx.Request] = []
    t = _scripted([httpx.Response(429, headers={"Retry-After": "2"}), httpx.Response(200, json=OK),
                   httpx.Response(429, headers={"Retry-After": "3600"})], calls)
    with Client("http://x", cache_dir=tmp_path, transport=t, retry=FAST) as c:
        assert c.datasets() == OK["datasets"]
        assert slept == [2.0]
        with pytest.raises(RateLimitError) as ei:  # longer than max_retry_after_s: give up at once
            c.datasets()
    assert ei.value.retry_after_s == 3600 and len(calls) == 3


def test_retry_on_connect_error_and_timeout(tmp_path: Path) -> None:
    from shadowmatch.client import TimeoutError as SMTimeout

    calls: list[httpx.Request] = []
    t = _scripted([httpx.ConnectError("refused"), httpx.ReadTimeout("slow"), httpx.Response(200, json=OK),
                   httpx.ReadTimeout("slow")] + [httpx.ConnectTimeout("slow")] * 2, calls)
    with Client("http://x", cache_dir=tmp_path, transport=t, retry=FAST) as c:
        assert c.datasets() == OK["datasets"]
        with pytest.raises(SMTimeout):
            c.datasets()
    assert len(calls) == 6
    with Client("http://127.0.0.1:9", cache_dir=tmp_path, retry=FAST) as c, pytest.raises(ConnectError):
        c.datasets()


def test_backoff_grows_with_jitter() -> None:
    from shadowmatch.client import ServerError

    p = RetryPolicy(max_attempts=6, backoff_s=1.0, backoff_max_s=5.0, jitter=0.5)
    err = ServerError("x", status_code=503)
    for retry, top in [(1, 1.0), (2, 2.0), (3, 4.0), (4, 5.0)]:
        d = [p.delay_s(retry, err) for _ in range(50)]
        assert all(top * 0.5 <= v <= top for v in d) and len(set(d)) > 1
    assert p.delay_s(6, err) is None


def test_tile_failing_its_etag_is_refused(tmp_path: Path, toy: Toy) -> None:
    from shadowmatch.client import IntegrityError

    with ArchiveReader(toy.path) as ar:
        tile = ar.tile_ids()[0]
        payload = ar.get_payload(tile)
    calls: list[httpx.Request] = []
    bad = httpx.Response(200, content=payload, headers={"ETag": '"ffffffffffffffffffffffffffffffff"'})
    good = httpx.Response(200, content=payload, headers={"ETag": etag_of(payload)})
    with Client("http://x", cache_dir=tmp_path, transport=_scripted([bad, good, bad, bad], calls)) as c:
        assert c.fetch_tile(DATASET, tile) == payload  # the second try is good
        with pytest.raises(IntegrityError, match="ETag"):
            c.fetch_tile(DATASET, tile)
    assert len(calls) == 4


# --- the async client --------------------------------------------------------------------------------

def test_async_client_asgi(asgi_transport, toy: Toy, tmp_path: Path, epochs) -> None:
    async def go() -> None:
        async with AsyncClient("http://test", transport=asgi_transport, cache_dir=tmp_path) as c:
            r = await c.download_region(DATASET, toy.bbox, progress=False)
            assert r.n_fetched == r.n_tiles > 0
            r2 = await c.download_region(DATASET, toy.bbox, progress=False)
            assert r2.n_fetched == 0
            local = await c.match(epochs[2], DATASET, offline=True)
            remote = await c.match_remote(epochs[2], DATASET)
            assert (local.lat_deg, local.lon_deg) == pytest.approx((remote.lat_deg, remote.lon_deg), abs=1e-10)
            fixes = await c.match(epochs, DATASET, offline=True)
            assert len(fixes) == len(epochs)
            assert len(await c.regions()) == 1

    asyncio.run(go())


def test_async_resume_after_failure(app_factory, toy: Toy, tmp_path: Path) -> None:
    app = app_factory()

    class Flaky(httpx.AsyncBaseTransport):
        def __init__(self, k: int) -> None:
            self.inner, self.k, self.n = httpx.ASGITransport(app), k, 0

        async def handle_async_request(self, request: httpx.Request) -> httpx.Response:
            if "/tiles/" in request.url.path:
                self.n += 1
                if self.n > self.k:
                    raise httpx.ConnectError("gone", request=request)
            return await self.inner.handle_async_request(request)

    async def go() -> None:
        async with AsyncClient("http://test", transport=Flaky(4), cache_dir=tmp_path, retry=FAST, max_workers=1) as c:
            with pytest.raises(ConnectError):
                await c.download_region(DATASET, toy.bbox, progress=False)
        assert len(_cached_files(tmp_path)) == 4
        async with AsyncClient("http://test", transport=httpx.ASGITransport(app), cache_dir=tmp_path) as c:
            r = await c.download_region(DATASET, toy.bbox, progress=False)
            assert r.n_skipped == 4 and r.n_fetched == r.n_tiles - 4

    asyncio.run(go())


def test_default_cache_dir_is_the_platforms(monkeypatch) -> None:
    import platformdirs

    from shadowmatch.client import default_cache_dir

    monkeypatch.delenv("SHADOWMATCH_CACHE_DIR", raising=False)
    assert default_cache_dir() == Path(platformdirs.user_cache_dir("shadowmatch", appauthor=False))
    monkeypatch.setenv("SHADOWMATCH_CACHE_DIR", "/tmp/x")
    assert default_cache_dir() == Path("/tmp/x")


def test_error_tree_is_drawn_and_exported() -> None:
    import shadowmatch.client as sc
    from shadowmatch.client import errors
    from shadowmatch.core.errors import ShadowMatchError

    for name in errors.__all__:
        obj = getattr(errors, name)
        if isinstance(obj, type):
            assert issubclass(obj, ShadowMatchError)
            assert name in errors.__doc__, f"{name} is missing from the drawn tree"
            assert name in sc.__all__
    assert set(sc.__all__) <= set(dir(sc)) | {"AsyncClient"}
    assert json.dumps(sorted(sc.__all__))


def test_cached_tiles_source_fetches_when_online(tmp_path: Path, toy: Toy) -> None:
    with ArchiveReader(toy.path) as ar:
        tiles = ar.tile_ids()[:2]
        payloads = {t: ar.get_payload(t) for t in tiles}
        meta = {"minzoom": ar.scheme.zoom, "maxzoom": ar.scheme.zoom, "points_per_side": ar.scheme.points_per_side}
    asked: list[TileId] = []

    def fetch(t: TileId) -> bytes | None:
        asked.append(t)
        return payloads.get(t)

    with TileCache(tmp_path) as cache:
        cache.set_dataset_info(DATASET, meta)
        offline = cache.source(DATASET)
        assert offline.get_decoded(tiles[0]) is None and offline.missing == {tiles[0]}
        online = cache.source(DATASET, fetch=fetch)
        d = online.get_decoded(tiles[0])
        assert d is not None and d.tile == tiles[0] and asked == [tiles[0]]
        assert online.get_decoded(tiles[0]) is d  # from memory now
        far = TileId(tiles[0].z, tiles[0].x + 50, tiles[0].y)
        assert online.get_decoded(far) is None and cache.entry(DATASET, far)[0] == "absent"
        assert offline.get_decoded(far) is None and far not in offline.missing


def test_a_dataset_rebuilt_on_another_grid_drops_its_tiles(tmp_path: Path, toy: Toy) -> None:
    with ArchiveReader(toy.path) as ar:
        t = ar.tile_ids()[0]
        payload = ar.get_payload(t)
        z, n = ar.scheme.zoom, ar.scheme.points_per_side
    with TileCache(tmp_path) as cache:
        cache.set_dataset_info(DATASET, {"zoom": z, "points_per_side": n, "build_id": "a"})
        cache.put(DATASET, t, payload)
        cache.set_dataset_info(DATASET, {"zoom": z, "points_per_side": n, "build_id": "b"})  # same grid
        assert cache.entry(DATASET, t) is not None
        cache.set_dataset_info(DATASET, {"zoom": z - 1, "points_per_side": 2 * n, "build_id": "c"})
        assert cache.entry(DATASET, t) is None and not cache.path_for(DATASET, t).exists()
