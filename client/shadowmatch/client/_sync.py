"""The synchronous client, :class:`Client`: the base's flows driven with blocking I/O.

Region downloads run on a thread pool over one ``httpx.Client`` (connection pooling, HTTP/1.1
keep-alive). Requests are retried as :class:`~shadowmatch.client.RetryPolicy` says.
"""

from __future__ import annotations

import time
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

__all__ = ["Client"]

T = TypeVar("T")


class Client(BaseClient):
    """A client of a shadowmatch server, with an on-disk tile cache for matching on the device.

    ::

        from shadowmatch.client import Client
        from shadowmatch.core.obs.nmea import read_nmea

        with Client("https://tiles.example.org", api_key="…") as c:
            c.download_region("hk-tst", (114.1763, 22.2974, 114.1802, 22.3023))   # once, resumable
            fixes = c.match(read_nmea("walk.nmea"), "hk-tst", offline=True)       # on the device

    ``Client(base_url, *, api_key=None, cache_dir=None, cache_max_bytes=4 GiB, transport=None,
    timeout=30, retry=None, max_workers=8)``: ``base_url`` the server (e.g. ``"http://127.0.0.1:8000"``);
    ``api_key`` sent as ``X-API-Key`` (default ``$SHADOWMATCH_API_KEY``); ``cache_dir`` the tile cache
    (default: the platform's user cache directory, see :func:`~shadowmatch.client.default_cache_dir`);
    ``cache_max_bytes`` its byte budget; ``transport`` an httpx transport (``httpx.MockTransport`` in
    tests); ``timeout`` per request [s]; ``retry`` the :class:`~shadowmatch.client.RetryPolicy`;
    ``max_workers`` parallel tile downloads.

    Use it as a context manager, or call :meth:`close`.
    """

    _http: httpx.Client

    def _open_http(self, options: dict[str, Any]) -> httpx.Client:
        import httpx

        return httpx.Client(**options, event_hooks={"request": [self._credentials.apply]})

    def close(self) -> None:
        """Close connections and the cache index."""
        if self._closed:
            return
        self._closed = True
        self._http.close()
        self._close_cache()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    # --- driving a flow ----------------------------------------------------------------------------
    def _run(self, flow: Flow[T]) -> T:
        """Run a flow to its result: each operation it yields is done here, and its outcome (or its
        exception) sent back in."""
        try:
            value: Any = None
            error: Exception | None = None
            while True:
                op = flow.send(value) if error is None else flow.throw(error)
                value, error = None, None
                try:
                    value = self._do(op)
                except Exception as exc:
                    error = exc
        except StopIteration as stop:
            return stop.value  # type: ignore[no-any-return]
        finally:
            flow.close()

    def _do(self, op: Op) -> Any:
        match op:
            case Send():
                with self._http.stream(op.method, op.path, **op.options) as r:
                    body = BoundedBody(r, op.max_bytes, f"{op.method} {r.request.url}")
                    for chunk in r.iter_bytes():
                        body.add(chunk)
                return body.response()
            case Sleep():
                time.sleep(op.seconds)
                return None
            case Work():
                return op.fn()
            case FetchTiles():
                return self._fetch_tiles(op)
        raise TypeError(f"not an operation: {op!r}")

    def _fetch_tiles(self, op: FetchTiles) -> list[TileId]:
        done: list[TileId] = []
        if not op.tiles:
            return done
        from concurrent.futures import ThreadPoolExecutor  # only downloads need it

        with ThreadPoolExecutor(max_workers=min(self.max_workers, len(op.tiles)),
                                thread_name_prefix="shadowmatch-dl") as pool:
            futures = [pool.submit(self._run, self._store_tile_flow(op.dataset, t, op.etags.get(t), op.size(t)))
                       for t in op.tiles]
            try:
                for t, f in zip(op.tiles, futures, strict=True):
                    n = f.result()
                    done.append(t)
                    op.step(n)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
        return done

    # --- the API -----------------------------------------------------------------------------------
    def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        """One API request with retries; returns a 2xx or 304 response, else raises our error."""
        return self._run(self._request_flow(method, path, kw))

    def datasets(self) -> list[dict[str, Any]]:
        """The datasets the server serves (``GET /v1/datasets``): dicts with ``id``, ``name``,
        ``build_id``, ``n_tiles``, ``bounds`` [deg], ``zoom``."""
        return self._run(self._datasets_flow())

    def dataset(self, dataset: str) -> dict[str, Any]:
        """One dataset's TileJSON (``GET /v1/datasets/{id}``); remembered in the cache for offline use."""
        return self._run(self._dataset_flow(dataset))

    def fetch_tile(self, dataset: str, tile: TileId, *, etag: str | None = None) -> bytes | None:
        """Download one tile and verify it (checksum, ETag, and ``etag`` if given); None on 404.

        A tile that fails verification is fetched once more before :class:`IntegrityError` is raised.
        """
        return self._run(self._fetch_tile_flow(dataset, tile, etag))

    def download_region(
        self,
        dataset: str,
        bbox: Sequence[float],
        *,
        progress: bool | ProgressCallback = True,
        name: str | None = None,
        verify_cached: bool = True,
        nav: bool = False,
    ) -> RegionDownload:
        """Cache every tile of ``dataset`` in ``bbox`` = (min_lon, min_lat, max_lon, max_lat) [deg].

        Asks for the manifest, says how many bytes it will fetch (``progress=True``: on stderr; or a
        callback ``progress(tiles_done, tiles_total, bytes_done, bytes_total)``), downloads the
        missing or changed tiles concurrently and verifies each (checksum and ETag). Resumable: a
        rerun fetches only what is missing or changed (``verify_cached`` re-reads cached tiles to
        check them, deleting and refetching any that are corrupt). Raises :class:`CacheError` if the
        region does not fit the cache's byte budget. ``nav=True`` also caches the server's broadcast
        navigation files for the region (:meth:`download_nav`), for matching raw measurements offline.
        """
        return self._run(self._download_flow(dataset, bbox, progress, name, verify_cached, nav))

    def download_nav(self, region: str | None = None) -> NavDownload:
        """Cache the server's broadcast navigation files (``GET /v1/nav``; a file already cached with the
        same ETag is not fetched again), recorded for ``region``. Needed to match Android raw measurements
        on the device (``match(raw_epochs, dataset, offline=True)``)."""
        return self._run(self._download_nav_flow(region))

    def regions(self) -> list[Region]:
        """The cached regions (:class:`~shadowmatch.client.Region`)."""
        return self.cache.regions()

    def evict(self, region: Any = None, *, dataset: str | None = None, older_than: Any = None) -> int:
        """Remove cached tiles (see :meth:`TileCache.evict`); returns the bytes freed."""
        return self.cache.evict(region, dataset=dataset, older_than=older_than)

    def match(
        self,
        epochs: EpochsIn,
        dataset: str,
        *,
        offline: bool = False,
        scheme: str | None = None,
        filter: str | None = None,
        config: Any = None,
    ) -> Fix | list[Fix]:
        """Match on the device with the cached tiles and the shared core.

        ``epochs``: one :class:`~shadowmatch.core.obs.observations.Epoch` (returns one
        :class:`~shadowmatch.core.match.fix.Fix`) or an iterable of them, e.g. ``read_nmea(path)`` (returns
        a list). ``scheme`` (``"ss33"``, ``"prob"``, …; default the core's), ``filter`` and ``config`` (a
        ``MatchConfig`` or a dict of its fields) set the matching options. ``offline=True`` never touches
        the network and raises :class:`MissingTilesError` naming the tiles that are not cached; otherwise
        missing tiles are downloaded first.
        """
        return self._run(self._match_flow(epochs, dataset, offline, scheme, filter, config))

    def match_remote(
        self,
        epochs: EpochsIn,
        dataset: str | None = None,
        *,
        scheme: str | None = None,
        filter: str | None = None,
        config: Any = None,
    ) -> Fix | list[Fix]:
        """Match on the server: ``POST /v1/match`` for one epoch, ``/v1/match/batch`` for several.

        Same arguments and results as :meth:`match`; ``dataset`` may be None when the server serves
        exactly one.
        """
        return self._run(self._match_remote_flow(epochs, dataset, scheme, filter, config))
