""":class:`BaseClient`: everything :class:`~shadowmatch.client.Client` and
:class:`~shadowmatch.client.AsyncClient` share, which is everything but the I/O.

Modelled on encode/httpx (``httpx/_client.py``: a ``BaseClient`` with the configuration and the pure
logic, ``Client`` and ``AsyncClient`` doing the I/O). Here the two share even the flows of their
methods, the way httpx's ``Auth.auth_flow`` serves both: each method that talks to the server is
written once, below, as a generator that *yields* the I/O it needs and is sent back the outcome:

- :class:`Send`: one HTTP request (no retries; the answer is the ``httpx.Response``, a transport
  failure is thrown back into the flow as its ``httpx.TransportError``);
- :class:`Sleep`: wait before a retry;
- :class:`Work`: CPU or disk work (planning a region, storing a tile, matching), which the async client
  runs in a worker thread so that its event loop stays responsive;
- :class:`FetchTiles`: download and store tiles concurrently (threads, or tasks on the event loop).

``Client`` drives a flow with blocking calls, ``AsyncClient`` with awaits; neither has any logic of its
own. Retry decisions, URLs and headers, turning answers into results or errors, region planning, which
tiles a match needs and matching on the device are the base's (with its helper modules ``_config``,
``_messages``, ``_download``, ``_ondevice``, ``_progress`` and the cache, ``_cache``).

httpx itself is imported when the first client is constructed, not with :mod:`shadowmatch.client`
(it costs ~100 ms of import time on top of numpy; ``tests/client/test_thin_install.py`` measures both).
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Generator, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any, TypeAlias, TypeVar

from shadowmatch.client._cache import DEFAULT_MAX_BYTES, TileCache
from shadowmatch.client._config import (
    DEFAULT_MAX_ANSWER_BYTES,
    DEFAULT_MAX_WORKERS,
    DEFAULT_TIMEOUT_S,
    Credentials,
    RetryPolicy,
    api_key_from_env,
    base_headers,
    make_timeout,
)
from shadowmatch.client._download import RegionDownload, bbox_param, plan_region
from shadowmatch.client._messages import (
    check_tile_response,
    dataset_path,
    datasets_of,
    json_body,
    manifest_path,
    match_body,
    parse_fix,
    parse_fixes,
    status_error,
    tile_path,
    tilejson_of,
    transport_error,
)
from shadowmatch.client._nav import (
    NavCache,
    NavDownload,
    as_raw_epochs,
    epochs_from_raw,
    is_raw_input,
    raw_match_body,
    uncovered,
)
from shadowmatch.client._ondevice import (
    EpochsIn,
    as_epochs,
    config_overrides,
    make_config,
    run_match,
    tiles_needed,
    unknown_tiles,
)
from shadowmatch.client._progress import Progress, ProgressCallback
from shadowmatch.client.errors import (
    ClientError,
    CorruptCacheError,
    IntegrityError,
    MissingNavError,
    MissingTilesError,
    NotFoundError,
    ProtocolError,
)
from shadowmatch.core.bbox import check_bbox
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import (
    DATASETS_PATH,
    MATCH_BATCH_PATH,
    MATCH_PATH,
    NAV_FILE_PATH,
    NAV_PATH,
    TILE_MEDIA_TYPE,
)

if TYPE_CHECKING:
    import httpx

    from shadowmatch.core.match.fix import Fix

__all__ = ["BaseClient", "FetchTiles", "Flow", "Op", "Send", "Sleep", "Work"]

log = logging.getLogger("shadowmatch.client")

T = TypeVar("T")


# --- the I/O a flow asks for --------------------------------------------------------------------------


@dataclass(frozen=True)
class Send:
    """One HTTP request to the server (``path`` relative to the base URL), without retries; its answer is
    read to at most ``max_bytes`` (:class:`~shadowmatch.client._messages.BoundedBody`)."""

    method: str
    path: str
    options: dict[str, Any]
    max_bytes: int


@dataclass(frozen=True)
class Sleep:
    """Wait ``seconds`` before a retry."""

    seconds: float


@dataclass(frozen=True)
class Work:
    """CPU or disk work: ``fn()``'s result is sent back (the async client runs it in a thread)."""

    fn: Callable[[], Any]


@dataclass(frozen=True)
class FetchTiles:
    """Download, verify and store ``tiles`` concurrently (each with :meth:`BaseClient._store_tile_flow`);
    the tiles done are sent back. ``etags`` the manifest's, where known."""

    dataset: str
    tiles: Sequence[TileId]
    etags: dict[TileId, str]
    progress: Progress | None = None
    sizes: dict[TileId, int] | None = None
    """The manifest's ``size_bytes`` of each tile, where known: the most its answer may hold; a tile with a
    size listed must exist (a 404 for it is an error, not an absent tile)."""

    def size(self, tile: TileId) -> int | None:
        return None if self.sizes is None else self.sizes.get(tile)

    def step(self, n_bytes: int) -> None:
        """One more tile done (``n_bytes`` stored)."""
        if self.progress is not None:
            self.progress.step(n_bytes)


Op: TypeAlias = Send | Sleep | Work | FetchTiles
Flow: TypeAlias = Generator[Op, Any, T]
"""A method's flow: yields the I/O it needs, is sent each outcome, returns the method's result."""


# --- the base -----------------------------------------------------------------------------------------


class BaseClient:
    """Configuration, the cache and the flows of a client (see the module docstring).

    ``base_url`` the server (e.g. ``"http://127.0.0.1:8000"``); ``api_key`` sent as ``X-API-Key``
    (default ``$SHADOWMATCH_API_KEY``); ``cache_dir`` the tile cache (default: the platform's user
    cache directory, see :func:`~shadowmatch.client.default_cache_dir`); ``cache_max_bytes`` its byte
    budget; ``transport`` an httpx transport (``httpx.MockTransport`` in tests; an async one for the
    async client); ``timeout`` per request [s]; ``retry`` the :class:`RetryPolicy`; ``max_workers``
    parallel tile downloads; ``max_answer_bytes`` the most bytes read of one answer (a tile: at most the
    manifest's ``size_bytes``), beyond which it is refused with :class:`ProtocolError`.
    """

    def __init__(
        self,
        base_url: str,
        *,
        api_key: str | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        cache_max_bytes: int | None = DEFAULT_MAX_BYTES,
        transport: httpx.BaseTransport | httpx.AsyncBaseTransport | None = None,
        timeout: float | httpx.Timeout | None = DEFAULT_TIMEOUT_S,
        retry: RetryPolicy | None = None,
        max_workers: int = DEFAULT_MAX_WORKERS,
        max_answer_bytes: int = DEFAULT_MAX_ANSWER_BYTES,
    ) -> None:
        import httpx  # deferred to here from the package's import (see the module docstring)

        self.base_url = base_url.rstrip("/")
        self.max_answer_bytes = max(1, int(max_answer_bytes))
        self.retry = retry or RetryPolicy()
        self.max_workers = max(1, int(max_workers))
        self._cache_args = (cache_dir, cache_max_bytes)
        self._cache: TileCache | None = None
        self._closed = False
        self._credentials = Credentials(api_key_from_env(api_key), self.base_url)
        self._http = self._open_http({
            "base_url": self.base_url,
            "headers": base_headers(),
            "timeout": make_timeout(timeout),
            "transport": transport,
            "limits": httpx.Limits(max_connections=max(10, self.max_workers),
                                   max_keepalive_connections=self.max_workers),
            "follow_redirects": True,
        })

    def _open_http(self, options: dict[str, Any]) -> Any:
        """The httpx client (``httpx.Client`` or ``httpx.AsyncClient``) with these options, and
        ``self._credentials`` as its request hook (the API key for the server's origin only)."""
        raise NotImplementedError

    @property
    def cache(self) -> TileCache:
        """The on-disk tile cache (opened on first use)."""
        if self._cache is None:
            self._cache = TileCache(self._cache_args[0], max_bytes=self._cache_args[1])
        return self._cache

    @property
    def nav_cache(self) -> NavCache:
        """The cached broadcast navigation files (beside the tiles, ``<cache>/nav``)."""
        return NavCache(self.cache.root)

    def _close_cache(self) -> None:
        if self._cache is not None:
            self._cache.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.base_url!r})"

    # --- requests with retries ---------------------------------------------------------------------
    def _request_flow(self, method: str, path: str, options: dict[str, Any],
                      max_bytes: int | None = None) -> Flow[httpx.Response]:
        """One API request with retries: a 2xx or 304 response (read to at most ``max_bytes``, default
        ``max_answer_bytes``), else our error (:mod:`.errors`)."""
        import httpx

        retry = 0
        cap = self.max_answer_bytes if max_bytes is None else max_bytes
        while True:
            try:
                r: httpx.Response = yield Send(method, path, options, cap)
            except httpx.RequestError as exc:
                err: ClientError = transport_error(exc, method, f"{self.base_url}{path}")
            else:
                status = status_error(r)
                if status is None:
                    return r
                err = status
            retry += 1
            delay = self.retry.delay_s(retry, err)
            if delay is None:
                raise err
            log.warning("%s %s: %s; retry %d/%d in %.2f s", method, path, type(err).__name__, retry,
                        self.retry.max_attempts - 1, delay)
            yield Sleep(delay)

    def _get_json_flow(self, path: str, what: str, **options: Any) -> Flow[Any]:
        return json_body((yield from self._request_flow("GET", path, options)), what)

    # --- datasets ----------------------------------------------------------------------------------
    def _datasets_flow(self) -> Flow[list[dict[str, Any]]]:
        return datasets_of((yield from self._get_json_flow(DATASETS_PATH, "list datasets")))

    def _dataset_flow(self, dataset: str) -> Flow[dict[str, Any]]:
        info = tilejson_of(dataset, (yield from self._get_json_flow(dataset_path(dataset), f"dataset {dataset!r}")))
        self.cache.set_dataset_info(dataset, info)
        return info

    # --- tiles -------------------------------------------------------------------------------------
    def _fetch_tile_flow(self, dataset: str, tile: TileId, etag: str | None,
                         size: int | None = None) -> Flow[bytes | None]:
        """One verified tile payload (fetched once more if it fails verification); None on 404. ``size``: the
        manifest's ``size_bytes``, the most the answer may hold."""
        t = TileId(*(int(v) for v in tile))
        cap = self.max_answer_bytes if size is None else min(self.max_answer_bytes, max(0, size))
        for attempt in (1, 2):
            try:
                r = yield from self._request_flow("GET", tile_path(dataset, t), {"headers": {"Accept": TILE_MEDIA_TYPE}},
                                                  cap)
            except NotFoundError:
                return None
            try:
                payload, _ = check_tile_response(t, r, etag)
                return payload
            except IntegrityError:
                if attempt == 2:
                    raise
                log.warning("tile %s/%s failed verification; fetching it again", dataset, t)
        return None  # pragma: no cover

    def _store_tile_flow(self, dataset: str, tile: TileId, etag: str | None, size: int | None = None) -> Flow[int]:
        """Fetch a tile into the cache (or record it absent); the bytes stored. A tile the manifest lists
        (``size`` given) that answers 404 is a :class:`ProtocolError`: the archive does not hold what its
        manifest says, and nothing is recorded absent."""
        payload = yield from self._fetch_tile_flow(dataset, tile, etag, size)
        if payload is None:
            if size is not None:
                raise ProtocolError(f"dataset {dataset!r}: tile {TileId(*tile)} is listed in the tile manifest but "
                                    "answers 404 (the archive changed on the server, or it serves another one); "
                                    "the region is not recorded: download it again")
            self.cache.mark_absent(dataset, [tile])
            return 0
        yield Work(partial(self.cache.put, dataset, tile, payload, etag))
        return len(payload)

    # --- navigation data ------------------------------------------------------------------------------
    def _download_nav_flow(self, region: str | None) -> Flow[NavDownload]:
        """Cache the server's navigation files (those not cached with the same ETag), for ``region``."""
        listing = yield from self._get_json_flow(NAV_PATH, "list navigation files")
        files = listing.get("files") if isinstance(listing, dict) else None
        if not isinstance(files, list):
            raise IntegrityError(f"GET {NAV_PATH}: the answer has no list of files")
        cache = self.nav_cache
        fetched = 0
        n_bytes = 0
        names = []
        for f in files:
            name = str(f.get("name", "")) if isinstance(f, dict) else ""
            old = cache.entries().get(name, {}).get("etag")
            headers = {"If-None-Match": old} if old and cache.has(name, old) else {}
            r = yield from self._request_flow("GET", NAV_FILE_PATH.format(name=name), {"headers": headers})
            etag = r.headers.get("etag")
            names.append(name)
            if r.status_code == 304 or cache.has(name, etag):
                continue
            yield Work(partial(cache.put, name, r.content, etag=etag, info=f, region=region))
            fetched += 1
            n_bytes += len(r.content)
        yield Work(partial(cache.tag, names, region))
        nav = yield Work(cache.nav)
        return NavDownload(n_files=len(files), n_fetched=fetched, bytes_fetched=n_bytes,
                           coverage=nav.span_text() if nav is not None else "no ephemerides", names=tuple(names))

    def _raw_flow(self, epochs: Any, offline: bool) -> Flow[tuple[list[Any], bool]]:
        """Raw measurements → epochs with the cached navigation data (fetched first when online and the
        cache does not cover them)."""
        raw, single = as_raw_epochs(epochs)
        cache = self.nav_cache
        nav = yield Work(cache.nav)
        gaps = yield Work(partial(uncovered, raw, nav))
        if gaps and not offline:
            yield from self._download_nav_flow(None)
            nav = yield Work(cache.nav)
            gaps = yield Work(partial(uncovered, raw, nav))
        if gaps or nav is None:
            raise MissingNavError(gaps, nav.span_text() if nav is not None else "no navigation data")
        eps = yield Work(partial(epochs_from_raw, raw, nav))
        return eps, single

    def _download_flow(self, dataset: str, bbox: Sequence[float], progress: bool | ProgressCallback,
                       name: str | None, verify_cached: bool, nav: bool = False) -> Flow[RegionDownload]:
        t0 = time.perf_counter()
        b = check_bbox(bbox)
        yield from self._dataset_flow(dataset)
        manifest = yield from self._get_json_flow(manifest_path(dataset), f"tile manifest of {dataset!r}",
                                                  params=bbox_param(b))
        plan = yield Work(partial(plan_region, self.cache, dataset, b, manifest, verify=verify_cached))
        plan.check_budget(self.cache.payload_budget())
        prog = Progress(progress, len(plan.todo), plan.todo_bytes, f"downloading {dataset}")
        prog.say(plan.summary())
        self.cache.mark_absent(dataset, plan.absent)
        fetched = yield FetchTiles(dataset, plan.todo, plan.todo_etags, prog, plan.todo_sizes)
        region = self.cache.add_region(dataset, b, name=name)
        yield Work(partial(self.cache.enforce_budget, protect=[(dataset, t) for t in plan.tiles]))
        yield Work(self.cache.checkpoint)
        if nav:
            yield from self._download_nav_flow(name or dataset)
        return RegionDownload(
            dataset=dataset, bbox=b, region=region, n_tiles=len(plan.tiles), n_fetched=len(fetched),
            n_skipped=len(plan.tiles) - len(plan.todo), n_absent=len(plan.absent), total_bytes=plan.total_bytes,
            bytes_fetched=prog.done_bytes, elapsed_s=time.perf_counter() - t0, fetched=fetched,
        )

    # --- matching ----------------------------------------------------------------------------------
    def _match_flow(self, epochs: EpochsIn, dataset: str, offline: bool, scheme: str | None,
                    filter: str | None, config: Any) -> Flow[Fix | list[Fix]]:
        """Match on the device: fetch what the search needs (offline: name what is missing), then match;
        tiles the matcher read beyond that are fetched and the match run again (at most 3 runs; offline they
        count as absent)."""
        if is_raw_input(epochs):
            eps, single = yield from self._raw_flow(epochs, offline)
        else:
            eps, single = as_epochs(epochs)
        cfg = make_config(config_overrides(scheme, filter, config))
        if not offline and self.cache.dataset_info(dataset) is None:
            yield from self._dataset_flow(dataset)
        need = tiles_needed(self.cache.scheme(dataset), eps, cfg)  # CacheError if never cached
        unknown = unknown_tiles(self.cache, dataset, need)
        if unknown:
            if offline:
                raise MissingTilesError(dataset, unknown)
            yield FetchTiles(dataset, unknown, {})
        missing: set[TileId] = set()
        for _ in range(3):
            fixes: list[Fix]
            fixes, missing, corrupt = yield Work(partial(run_match, self.cache, dataset, eps, cfg))
            if corrupt and offline:  # deleted as they were found: the region needs them downloaded again
                raise CorruptCacheError(f"dataset {dataset!r}: {len(corrupt)} cached tile(s) needed for matching "
                                        f"failed verification and were deleted ({next(iter(corrupt.values()))}); "
                                        "download the region again, or match with offline=False")
            if not missing or (offline and fixes):
                # offline, tiles a filter read beyond the initial fixes' searches (about its own prediction)
                # count as absent, as they would in an archive without them
                return fixes[0] if single else fixes
            if offline:
                raise MissingTilesError(dataset, missing)
            yield FetchTiles(dataset, sorted(missing), {})
        raise MissingTilesError(dataset, missing)

    def _match_remote_flow(self, epochs: EpochsIn, dataset: str | None, scheme: str | None,
                           filter: str | None, config: Any) -> Flow[Fix | list[Fix]]:
        if is_raw_input(epochs):
            raw, single = as_raw_epochs(epochs)
            body = raw_match_body(dataset, raw, config_overrides(scheme, filter, config), batch=not single)
        else:
            eps, single = as_epochs(epochs)
            body = match_body(dataset, eps, config_overrides(scheme, filter, config), batch=not single)
        path = MATCH_PATH if single else MATCH_BATCH_PATH
        data = json_body((yield from self._request_flow("POST", path, {"json": body})), f"POST {path}")
        return parse_fix(data, f"POST {path}") if single else parse_fixes(data, f"POST {path}")
