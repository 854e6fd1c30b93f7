"""The asynchronous client, :class:`AsyncClient`: the base's flows driven with awaits.

::

    async with AsyncClient("http://127.0.0.1:8000") as c:
        await c.download_region("hk-tst", bbox)
        fix = await c.match(epoch, "hk-tst", offline=True)

Tile downloads run concurrently on the event loop (at most ``max_workers`` at a time); cache writes
and matching (CPU work) run in worker threads so the loop stays responsive. In tests, pass
``transport=httpx.ASGITransport(app)`` to talk to the server app in process. Imported on first use of
``shadowmatch.client.AsyncClient`` (asyncio costs ~20 ms of import time).
"""

from __future__ import annotations

import asyncio
from collections.abc import Sequence
from types import TracebackType
from typing import TYPE_CHECKING, Any, TypeVar

from shadowmatch.client._base import BaseClient, FetchTiles, Flow, Op, Send, Sleep, Work
from shadowmatch.client._cache import Region
from shadowmatch.client._download import RegionDownload
from shadowmatch.client._messages import BoundedBody
from shadowmatch.client._nav import NavDownload
from shadowmatch.client._ondevice import EpochsIn
from shadowmatch.client._progress import ProgressCallback
from shadowmatch.core.tiles.tiling import TileId

if TYPE_CHECKING:
    import httpx

    from shadowmatch.core.match.fix import Fix

__all__ = ["AsyncClient"]

T = TypeVar("T")


class AsyncClient(BaseClient):
    """The asynchronous twin of :class:`~shadowmatch.client.Client` (same arguments, with an async
    ``transport`` such as ``httpx.ASGITransport``; same methods, awaited). Use it with ``async with``,
    or call ``await aclose()``."""

    _http: httpx.AsyncClient

    def _open_http(self, options: dict[str, Any]) -> httpx.AsyncClient:
        import httpx

        return httpx.AsyncClient(**options, event_hooks={"request": [self._credentials.apply_async]})

    async def aclose(self) -> None:
        """Close connections and the cache index."""
        if self._closed:
            return
        self._closed = True
        await self._http.aclose()
        self._close_cache()

    async def __aenter__(self) -> AsyncClient:
        return self

    async def __aexit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        await self.aclose()

    # --- driving a flow ----------------------------------------------------------------------------
    async def _run(self, flow: Flow[T]) -> T:
        """Run a flow to its result (see :meth:`Client._run <shadowmatch.client.Client._run>`)."""
        try:
            value: Any = None
            error: Exception | None = None
            while True:
                op = flow.send(value) if error is None else flow.throw(error)
                value, error = None, None
                try:
                    value = await self._do(op)
                except Exception as exc:
                    error = exc
        except StopIteration as stop:
            return stop.value  # type: ignore[no-any-return]
        finally:
            flow.close()

    async def _do(self, op: Op) -> Any:
        match op:
            case Send():
                async with self._http.stream(op.method, op.path, **op.options) as r:
                    body = BoundedBody(r, op.max_bytes, f"{op.method} {r.request.url}")
                    async for chunk in r.aiter_bytes():
                        body.add(chunk)
                return body.response()
            case Sleep():
                await asyncio.sleep(op.seconds)
                return None
            case Work():
                return await asyncio.to_thread(op.fn)
            case FetchTiles():
                return await self._fetch_tiles(op)
        raise TypeError(f"not an operation: {op!r}")

    async def _fetch_tiles(self, op: FetchTiles) -> list[TileId]:
        done: list[TileId] = []
        if not op.tiles:
            return done
        sem = asyncio.Semaphore(self.max_workers)

        async def one(t: TileId) -> None:
            async with sem:
                n = await self._run(self._store_tile_flow(op.dataset, t, op.etags.get(t), op.size(t)))
            done.append(t)
            op.step(n)

        tasks = [asyncio.ensure_future(one(t)) for t in op.tiles]
        try:
            await asyncio.gather(*tasks)
        except BaseException:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            raise
        return done

    # --- the API (documented on Client) ------------------------------------------------------------
    async def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        """One API request with retries; returns a 2xx or 304 response, else raises our error."""
        return await self._run(self._request_flow(method, path, kw))

    async def datasets(self) -> list[dict[str, Any]]:
        """The datasets the server serves (``GET /v1/datasets``)."""
        return await self._run(self._datasets_flow())

    async def dataset(self, dataset: str) -> dict[str, Any]:
        """One dataset's TileJSON; remembered in the cache for offline use."""
        return await self._run(self._dataset_flow(dataset))

    async def fetch_tile(self, dataset: str, tile: TileId, *, etag: str | None = None) -> bytes | None:
        """Download one tile and verify it; None on 404 (see :meth:`Client.fetch_tile`)."""
        return await self._run(self._fetch_tile_flow(dataset, tile, etag))

    async def download_region(self, dataset: str, bbox: Sequence[float], *, progress: bool | ProgressCallback = True,
                              name: str | None = None, verify_cached: bool = True, nav: bool = False) -> RegionDownload:
        """Cache every tile of ``dataset`` in ``bbox`` (see :meth:`Client.download_region`)."""
        return await self._run(self._download_flow(dataset, bbox, progress, name, verify_cached, nav))

    async def download_nav(self, region: str | None = None) -> NavDownload:
        """Cache the server's broadcast navigation files (see :meth:`Client.download_nav`)."""
        return await self._run(self._download_nav_flow(region))

    async def regions(self) -> list[Region]:
        """The cached regions."""
        return self.cache.regions()

    async def evict(self, region: Any = None, *, dataset: str | None = None, older_than: Any = None) -> int:
        """Remove cached tiles; returns the bytes freed."""
        return self.cache.evict(region, dataset=dataset, older_than=older_than)

    async def match(self, epochs: EpochsIn, dataset: str, *, offline: bool = False, scheme: str | None = None,
                    filter: str | None = None, config: Any = None) -> Fix | list[Fix]:
        """Match on the device with the cached tiles (see :meth:`Client.match`)."""
        return await self._run(self._match_flow(epochs, dataset, offline, scheme, filter, config))

    async def match_remote(self, epochs: EpochsIn, dataset: str | None = None, *, scheme: str | None = None,
                           filter: str | None = None, config: Any = None) -> Fix | list[Fix]:
        """Match on the server (see :meth:`Client.match_remote`)."""
        return await self._run(self._match_remote_flow(epochs, dataset, scheme, filter, config))
