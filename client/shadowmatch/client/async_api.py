"""The asynchronous client: :class:`AsyncClient`, the same methods as :class:`~shadowmatch.client.sync.Client`.

::

    async with AsyncClient("http://127.0.0.1:8000") as c:
        await c.download_region("hk-tst", bbox)
        fix = await c.match(epoch, "hk-tst", offline=True)

Tile downloads run concurrently on the event loop (at most ``max_workers`` at a time); cache writes
and matching (CPU work) run in worker threads so the loop stays responsive. In tests, pass
``transport=httpx.ASGITransport(app)`` to talk to the server app in process.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any

import httpx

from shadowmatch.client import api
from shadowmatch.client._cache import DEFAULT_MAX_BYTES, Region, TileCache
from shadowmatch.client.api import EpochsIn, ProgressCallback, RegionDownload, RetryPolicy
from shadowmatch.client.errors import (
    CacheError,
    ClientError,
    IntegrityError,
    MissingTilesError,
    NotFoundError,
    ProtocolError,
)
from shadowmatch.core.tiles import TileId

if TYPE_CHECKING:
    from shadowmatch.core.fix import Fix

__all__ = ["AsyncClient"]

log = logging.getLogger("shadowmatch.client")


class AsyncClient:
    """The asynchronous twin of :class:`~shadowmatch.client.sync.Client` (same arguments, same
    methods, awaited). Use it with ``async with``, or call ``await aclose()``."""

    def __init__(
        self,
        base_url: str,
        *,
        api_key: str | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        cache_max_bytes: int | None = DEFAULT_MAX_BYTES,
        transport: httpx.AsyncBaseTransport | None = None,
        timeout: float | httpx.Timeout | None = api.DEFAULT_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        max_workers: int = 8,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.retry = retry or RetryPolicy()
        self.max_workers = max(1, int(max_workers))
        self._http = httpx.AsyncClient(
            base_url=self.base_url,
            headers=api.base_headers(api.api_key_from_env(api_key)),
            timeout=api.make_timeout(timeout),
            transport=transport,
            limits=httpx.Limits(max_connections=max(10, self.max_workers), max_keepalive_connections=self.max_workers),
            follow_redirects=True,
        )
        self._cache_args = (cache_dir, cache_max_bytes)
        self._cache: TileCache | None = None
        self._closed = False

    @property
    def cache(self) -> TileCache:
        """The on-disk tile cache (opened on first use)."""
        if self._cache is None:
            self._cache = TileCache(self._cache_args[0], max_bytes=self._cache_args[1])
        return self._cache

    async def aclose(self) -> None:
        """Close connections and the cache index."""
        if self._closed:
            return
        self._closed = True
        await self._http.aclose()
        if self._cache is not None:
            self._cache.close()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        await self.aclose()

    def __repr__(self) -> str:
        return f"AsyncClient({self.base_url!r})"

    async def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        """One API request with retries; returns a 2xx or 304 response, else raises our error."""
        retry = 0
        while True:
            try:
                r = await self._http.request(method, path, **kw)
            except httpx.TransportError as exc:
                err: ClientError = api.transport_error(exc, method, f"{self.base_url}{path}")
            else:
                if r.status_code < 400:
                    return r
                err = api.status_error(r)
            retry += 1
            delay = self.retry.delay_s(retry, err)
            if delay is None:
                raise err
            log.warning("%s %s: %s; retry %d/%d in %.2f s", method, path, type(err).__name__, retry,
                        self.retry.max_attempts - 1, delay)
            await asyncio.sleep(delay)

    async def _json(self, path: str, what: str, **kw: Any) -> Any:
        return api.json_body(await self.request("GET", path, **kw), what)

    async def datasets(self) -> list[dict[str, Any]]:
        """The datasets the server serves (``GET /v1/datasets``)."""
        body = await self._json("/v1/datasets", "list datasets")
        if not isinstance(body, dict) or not isinstance(body.get("datasets"), list):
            raise ProtocolError("GET /v1/datasets: expected {'datasets': [...]}")
        return list(body["datasets"])

    async def dataset(self, dataset: str) -> dict[str, Any]:
        """One dataset's TileJSON; remembered in the cache for offline use."""
        info = await self._json(api.dataset_path(dataset), f"dataset {dataset!r}")
        if not isinstance(info, dict):
            raise ProtocolError(f"dataset {dataset!r}: TileJSON is not an object")
        self.cache.set_dataset_info(dataset, info)
        return info

    async def fetch_tile(self, dataset: str, tile: TileId, *, etag: str | None = None) -> bytes | None:
        """Download one tile and verify it; None on 404 (see :meth:`Client.fetch_tile`)."""
        t = TileId(*(int(v) for v in tile))
        for attempt in (1, 2):
            try:
                r = await self.request("GET", api.tile_path(dataset, t), headers={"Accept": api.TILE_MEDIA_TYPE})
            except NotFoundError:
                return None
            try:
                payload, _ = api.check_tile_response(t, r, etag)
                return payload
            except IntegrityError:
                if attempt == 2:
                    raise
                log.warning("tile %s/%s failed verification; fetching it again", dataset, t)
        return None  # pragma: no cover

    async def _store_tile(self, dataset: str, tile: TileId, etag: str | None) -> int:
        payload = await self.fetch_tile(dataset, tile, etag=etag)
        if payload is None:
            self.cache.mark_absent(dataset, [tile])
            return 0
        await asyncio.to_thread(self.cache.put, dataset, tile, payload, etag)
        return len(payload)

    async def _fetch_many(self, dataset: str, tiles: Sequence[TileId], etags: dict[TileId, str] | None,
                          progress: api.Progress | None) -> list[TileId]:
        done: list[TileId] = []
        if not tiles:
            return done
        sem = asyncio.Semaphore(self.max_workers)

        async def one(t: TileId) -> None:
            async with sem:
                n = await self._store_tile(dataset, t, (etags or {}).get(t))
            done.append(t)
            if progress is not None:
                progress.step(n)

        tasks = [asyncio.ensure_future(one(t)) for t in tiles]
        try:
            await asyncio.gather(*tasks)
        except BaseException:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            raise
        return done

    async def download_region(
        self,
        dataset: str,
        bbox: Sequence[float],
        *,
        progress: bool | ProgressCallback = True,
        name: str | None = None,
        verify_cached: bool = True,
    ) -> RegionDownload:
        """Cache every tile of ``dataset`` in ``bbox`` (see :meth:`Client.download_region`)."""
        t0 = time.perf_counter()
        b = api.check_bbox(bbox)
        await self.dataset(dataset)
        manifest = await self._json(f"{api.dataset_path(dataset)}/tiles", f"tile manifest of {dataset!r}",
                                    params={"bbox": ",".join(repr(v) for v in b)})
        plan = await asyncio.to_thread(api.plan_region, self.cache, dataset, b, manifest, verify=verify_cached)
        budget = self.cache.max_bytes
        if budget is not None and plan.total_bytes > budget:
            raise CacheError(
                f"region of {dataset!r} needs {api.mb(plan.total_bytes)}, more than the cache's budget of "
                f"{api.mb(budget)}; pick a smaller bbox or a larger cache_max_bytes"
            )
        prog = api.Progress(progress, len(plan.todo), plan.todo_bytes, f"downloading {dataset}")
        prog.say(
            f"{dataset}: {len(plan.tiles)} tiles ({api.mb(plan.total_bytes)}) in the region; "
            f"{len(plan.tiles) - len(plan.todo)} already cached; fetching {len(plan.todo)} tiles "
            f"({api.mb(plan.todo_bytes)})"
        )
        self.cache.mark_absent(dataset, plan.absent)
        etags = {t: plan.tiles[t][1] for t in plan.todo}
        fetched = await self._fetch_many(dataset, plan.todo, etags, prog)
        region = self.cache.add_region(dataset, b, name=name)
        self.cache.enforce_budget(protect=[(dataset, t) for t in plan.tiles])
        return RegionDownload(
            dataset=dataset, bbox=b, region=region, n_tiles=len(plan.tiles), n_fetched=len(fetched),
            n_skipped=len(plan.tiles) - len(plan.todo), n_absent=len(plan.absent), total_bytes=plan.total_bytes,
            bytes_fetched=prog.done_bytes, elapsed_s=time.perf_counter() - t0, fetched=fetched,
        )

    async def regions(self) -> list[Region]:
        """The cached regions."""
        return self.cache.regions()

    async def evict(self, region: Any = None, *, dataset: str | None = None, older_than: Any = None) -> int:
        """Remove cached tiles; returns the bytes freed."""
        return self.cache.evict(region, dataset=dataset, older_than=older_than)

    async def match(
        self,
        epochs: EpochsIn,
        dataset: str,
        *,
        offline: bool = False,
        scheme: str | None = None,
        filter: str | None = None,
        config: Any = None,
    ) -> Fix | list[Fix]:
        """Match on the device with the cached tiles (see :meth:`Client.match`)."""
        eps, single = api.as_epochs(epochs)
        cfg = api.make_config(api.config_overrides(scheme, filter, config))
        if not offline and self.cache.dataset_info(dataset) is None:
            await self.dataset(dataset)
        scheme_ = self.cache.scheme(dataset)  # CacheError if the dataset was never cached
        need = api.tiles_needed(scheme_, eps, api.search_radius_m(cfg))
        unknown = api.unknown_tiles(self.cache, dataset, need)
        if unknown:
            if offline:
                raise MissingTilesError(dataset, unknown)
            await self._fetch_many(dataset, unknown, None, None)
        missing: set[TileId] = set()
        for _ in range(3):
            fixes, missing = await asyncio.to_thread(api.run_match, self.cache, dataset, eps, cfg)
            if not missing:
                return fixes[0] if single else fixes
            if offline:
                raise MissingTilesError(dataset, missing)
            await self._fetch_many(dataset, sorted(missing), None, None)
        raise MissingTilesError(dataset, missing)

    async def match_remote(
        self,
        epochs: EpochsIn,
        dataset: str | None = None,
        *,
        scheme: str | None = None,
        filter: str | None = None,
        config: Any = None,
    ) -> Fix | list[Fix]:
        """Match on the server (see :meth:`Client.match_remote`)."""
        eps, single = api.as_epochs(epochs)
        over = api.config_overrides(scheme, filter, config)
        if single:
            r = await self.request("POST", "/v1/match", json=api.match_body(dataset, eps[0], over))
            return api.parse_fix(api.json_body(r, "POST /v1/match"), "POST /v1/match")
        r = await self.request("POST", "/v1/match/batch", json=api.batch_body(dataset, eps, over))
        return api.parse_fixes(api.json_body(r, "POST /v1/match/batch"), "POST /v1/match/batch")
