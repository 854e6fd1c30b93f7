"""The synchronous client: :class:`Client`.

::

    from shadowmatch.client import Client
    from shadowmatch.core.nmea import read_nmea

    with Client("https://tiles.example.org", api_key="…") as c:
        c.download_region("hk-tst", (114.1763, 22.2974, 114.1802, 22.3023))   # once, resumable
        fixes = c.match(read_nmea("walk.nmea"), "hk-tst", offline=True)       # on the device

Region downloads run on a thread pool over one ``httpx.Client`` (connection pooling, HTTP/1.1
keep-alive). Requests are retried as :class:`~shadowmatch.client.api.RetryPolicy` says.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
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

__all__ = ["Client"]

log = logging.getLogger("shadowmatch.client")


class Client:
    """A client of a shadowmatch server, with an on-disk tile cache for matching on the device.

    ``base_url`` the server (e.g. ``"http://127.0.0.1:8000"``); ``api_key`` sent as ``X-API-Key``
    (default ``$SHADOWMATCH_API_KEY``); ``cache_dir`` the tile cache (default: the platform's user
    cache directory, see :func:`~shadowmatch.client.default_cache_dir`); ``cache_max_bytes`` its
    byte budget; ``transport`` an httpx transport (``httpx.MockTransport`` in tests); ``timeout`` per
    request [s]; ``retry`` the :class:`RetryPolicy`; ``max_workers`` parallel tile downloads.

    Use it as a context manager, or call :meth:`close`.
    """

    def __init__(
        self,
        base_url: str,
        *,
        api_key: str | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        cache_max_bytes: int | None = DEFAULT_MAX_BYTES,
        transport: httpx.BaseTransport | None = None,
        timeout: float | httpx.Timeout | None = api.DEFAULT_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        max_workers: int = 8,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.retry = retry or RetryPolicy()
        self.max_workers = max(1, int(max_workers))
        self._http = httpx.Client(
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

    # --- lifecycle ---------------------------------------------------------------------------------
    @property
    def cache(self) -> TileCache:
        """The on-disk tile cache (opened on first use)."""
        if self._cache is None:
            self._cache = TileCache(self._cache_args[0], max_bytes=self._cache_args[1])
        return self._cache

    def close(self) -> None:
        """Close connections and the cache index."""
        if self._closed:
            return
        self._closed = True
        self._http.close()
        if self._cache is not None:
            self._cache.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Client({self.base_url!r})"

    # --- requests with retries ---------------------------------------------------------------------
    def request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        """One API request with retries; returns a 2xx or 304 response, else raises our error."""
        retry = 0
        while True:
            try:
                r = self._http.request(method, path, **kw)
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
            time.sleep(delay)

    def _json(self, path: str, what: str, **kw: Any) -> Any:
        return api.json_body(self.request("GET", path, **kw), what)

    # --- datasets ----------------------------------------------------------------------------------
    def datasets(self) -> list[dict[str, Any]]:
        """The datasets the server serves (``GET /v1/datasets``): dicts with ``id``, ``name``,
        ``build_id``, ``n_tiles``, ``bounds`` [deg], ``zoom``."""
        body = self._json("/v1/datasets", "list datasets")
        if not isinstance(body, dict) or not isinstance(body.get("datasets"), list):
            raise ProtocolError("GET /v1/datasets: expected {'datasets': [...]}")
        return list(body["datasets"])

    def dataset(self, dataset: str) -> dict[str, Any]:
        """One dataset's TileJSON (``GET /v1/datasets/{id}``); remembered in the cache for offline use."""
        info = self._json(api.dataset_path(dataset), f"dataset {dataset!r}")
        if not isinstance(info, dict):
            raise ProtocolError(f"dataset {dataset!r}: TileJSON is not an object")
        self.cache.set_dataset_info(dataset, info)
        return info

    # --- tiles -------------------------------------------------------------------------------------
    def fetch_tile(self, dataset: str, tile: TileId, *, etag: str | None = None) -> bytes | None:
        """Download one tile and verify it (checksum, ETag, and ``etag`` if given); None on 404.

        A tile that fails verification is fetched once more before :class:`IntegrityError` is raised.
        """
        t = TileId(*(int(v) for v in tile))
        for attempt in (1, 2):
            try:
                r = self.request("GET", api.tile_path(dataset, t), headers={"Accept": api.TILE_MEDIA_TYPE})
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

    def _store_tile(self, dataset: str, tile: TileId, etag: str | None) -> int:
        payload = self.fetch_tile(dataset, tile, etag=etag)
        if payload is None:
            self.cache.mark_absent(dataset, [tile])
            return 0
        self.cache.put(dataset, tile, payload, etag)
        return len(payload)

    def _fetch_many(self, dataset: str, tiles: Sequence[TileId], etags: dict[TileId, str] | None,
                    progress: api.Progress | None) -> list[TileId]:
        done: list[TileId] = []
        if not tiles:
            return done

        def one(t: TileId) -> tuple[TileId, int]:
            return t, self._store_tile(dataset, t, (etags or {}).get(t))

        with ThreadPoolExecutor(max_workers=min(self.max_workers, len(tiles)),
                                thread_name_prefix="shadowmatch-dl") as pool:
            futures = [pool.submit(one, t) for t in tiles]
            try:
                for f in futures:
                    t, n = f.result()
                    done.append(t)
                    if progress is not None:
                        progress.step(n)
            except BaseException:
                for f in futures:
                    f.cancel()
                raise
        return done

    def download_region(
        self,
        dataset: str,
        bbox: Sequence[float],
        *,
        progress: bool | ProgressCallback = True,
        name: str | None = None,
        verify_cached: bool = True,
    ) -> RegionDownload:
        """Cache every tile of ``dataset`` in ``bbox`` = (min_lon, min_lat, max_lon, max_lat) [deg].

        Asks for the manifest, says how many bytes it will fetch (``progress=True``: on stderr; or a
        callback ``progress(tiles_done, tiles_total, bytes_done, bytes_total)``), downloads the
        missing or changed tiles concurrently and verifies each (checksum and ETag). Resumable: a
        rerun fetches only what is missing or changed (``verify_cached`` re-reads cached tiles to
        check them, deleting and refetching any that are corrupt). Raises :class:`CacheError` if the
        region does not fit the cache's byte budget.
        """
        t0 = time.perf_counter()
        b = api.check_bbox(bbox)
        self.dataset(dataset)
        manifest = self._json(f"{api.dataset_path(dataset)}/tiles", f"tile manifest of {dataset!r}",
                              params={"bbox": ",".join(repr(v) for v in b)})
        plan = api.plan_region(self.cache, dataset, b, manifest, verify=verify_cached)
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
        fetched = self._fetch_many(dataset, plan.todo, etags, prog)
        region = self.cache.add_region(dataset, b, name=name)
        self.cache.enforce_budget(protect=[(dataset, t) for t in plan.tiles])
        return RegionDownload(
            dataset=dataset, bbox=b, region=region, n_tiles=len(plan.tiles), n_fetched=len(fetched),
            n_skipped=len(plan.tiles) - len(plan.todo), n_absent=len(plan.absent), total_bytes=plan.total_bytes,
            bytes_fetched=prog.done_bytes, elapsed_s=time.perf_counter() - t0, fetched=fetched,
        )

    def regions(self) -> list[Region]:
        """The cached regions (:class:`~shadowmatch.client.Region`)."""
        return self.cache.regions()

    def evict(self, region: Any = None, *, dataset: str | None = None, older_than: Any = None) -> int:
        """Remove cached tiles (see :meth:`TileCache.evict`); returns the bytes freed."""
        return self.cache.evict(region, dataset=dataset, older_than=older_than)

    # --- matching ----------------------------------------------------------------------------------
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

        ``epochs``: one :class:`~shadowmatch.core.observations.Epoch` (returns one
        :class:`~shadowmatch.core.fix.Fix`) or an iterable of them, e.g. ``read_nmea(path)`` (returns
        a list). ``scheme`` (``"ss33"``, ``"prob"``, …; default the core's), ``filter`` and ``config`` (a ``MatchConfig`` or a dict
        of its fields) set the matching options. ``offline=True`` never touches the network and
        raises :class:`MissingTilesError` naming the tiles that are not cached; otherwise missing
        tiles are downloaded first.
        """
        eps, single = api.as_epochs(epochs)
        cfg = api.make_config(api.config_overrides(scheme, filter, config))
        if not offline and self.cache.dataset_info(dataset) is None:
            self.dataset(dataset)
        scheme_ = self.cache.scheme(dataset)  # CacheError if the dataset was never cached
        need = api.tiles_needed(scheme_, eps, api.search_radius_m(cfg))
        unknown = api.unknown_tiles(self.cache, dataset, need)
        if unknown:
            if offline:
                raise MissingTilesError(dataset, unknown)
            self._fetch_many(dataset, unknown, None, None)
        missing: set[TileId] = set()
        for _ in range(3):
            fixes, missing = api.run_match(self.cache, dataset, eps, cfg)
            if not missing:
                return fixes[0] if single else fixes
            if offline:
                raise MissingTilesError(dataset, missing)
            self._fetch_many(dataset, sorted(missing), None, None)
        raise MissingTilesError(dataset, missing)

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
        eps, single = api.as_epochs(epochs)
        over = api.config_overrides(scheme, filter, config)
        if single:
            r = self.request("POST", "/v1/match", json=api.match_body(dataset, eps[0], over))
            return api.parse_fix(api.json_body(r, "POST /v1/match"), "POST /v1/match")
        r = self.request("POST", "/v1/match/batch", json=api.batch_body(dataset, eps, over))
        return api.parse_fixes(api.json_body(r, "POST /v1/match/batch"), "POST /v1/match/batch")
