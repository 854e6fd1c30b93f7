"""What :class:`~shadowmatch.client.sync.Client` and :class:`~shadowmatch.client.async_api.AsyncClient`
share: the retry policy, URL building, turning responses into results or errors, the region plan, and
matching on the device with the shared core (CPU work, no I/O).

The HTTP API is specified in ``docs/api.md``.
"""

from __future__ import annotations

import json
import logging
import math
import os
import random
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeAlias

import httpx

from shadowmatch.client._cache import BBox, CachedTiles, TileCache, check_dataset_id
from shadowmatch.client.errors import (
    ClientError,
    ConnectError,
    HTTPStatusError,
    IntegrityError,
    MissingTilesError,
    ProtocolError,
    RateLimitError,
    TimeoutError,
    TransportError,
    error_for_status,
)
from shadowmatch.core.archive import etag_of
from shadowmatch.core.errors import InputError, MatchError, TileFormatError
from shadowmatch.core.tileformat import verify_tile
from shadowmatch.core.tiles import TileId, TileScheme

if TYPE_CHECKING:  # pydantic models are imported on first use: ~90 ms of import time
    from shadowmatch.core.fix import Fix
    from shadowmatch.core.matching import MatchConfig
    from shadowmatch.core.observations import Epoch

__all__ = [
    "DEFAULT_TIMEOUT_S",
    "USER_AGENT",
    "ProgressCallback",
    "RegionDownload",
    "RegionPlan",
    "RetryPolicy",
]

log = logging.getLogger("shadowmatch.client")

DEFAULT_TIMEOUT_S = 30.0
"""Default timeout of one request [s] (connecting: at most 10 s)."""
USER_AGENT = "shadowmatch-client/0.1"
TILE_MEDIA_TYPE = "application/vnd.shadowmatch.tile"
ProgressCallback = Callable[[int, int, int, int], None]
"""``progress(tiles_done, tiles_total, bytes_done, bytes_total)``, called after every tile."""

EpochsIn: TypeAlias = "Epoch | Iterable[Epoch]"


@dataclass(frozen=True)
class RetryPolicy:
    """When and how long to wait before trying a request again.

    Retried: connection errors, timeouts, 5xx, and 429 (after ``Retry-After`` seconds if the server
    sent it, at most ``max_retry_after_s``; a longer wait raises :class:`RateLimitError` at once).
    Never retried: any other 4xx. ``max_attempts`` counts the first try. The n-th retry waits
    ``min(backoff_max_s, backoff_s * 2**(n-1))`` scaled by a random factor in ``[1 - jitter, 1]``.
    """

    max_attempts: int = 4
    backoff_s: float = 0.25
    backoff_max_s: float = 8.0
    jitter: float = 0.5
    max_retry_after_s: float = 60.0

    def __post_init__(self) -> None:
        if self.max_attempts < 1:
            raise InputError(f"max_attempts must be ≥ 1, got {self.max_attempts}")
        if not (0.0 <= self.jitter <= 1.0):
            raise InputError(f"jitter must be in [0, 1], got {self.jitter}")
        if self.backoff_s < 0 or self.backoff_max_s < 0:
            raise InputError("backoff_s and backoff_max_s must be ≥ 0")

    def delay_s(self, retry: int, error: ClientError) -> float | None:
        """Seconds to wait before retry number ``retry`` (1, 2, …) after ``error``; None: do not retry."""
        if retry >= self.max_attempts or not is_retryable(error):
            return None
        if isinstance(error, RateLimitError) and error.retry_after_s is not None:
            if error.retry_after_s > self.max_retry_after_s:
                return None
            return max(0.0, error.retry_after_s)
        base = min(self.backoff_max_s, self.backoff_s * 2.0 ** (retry - 1))
        return base * (1.0 - self.jitter * random.random())


def is_retryable(error: ClientError) -> bool:
    """Connection errors, timeouts, 5xx and 429 are worth retrying; other errors are not."""
    if isinstance(error, TransportError):
        return True
    if isinstance(error, HTTPStatusError):
        return error.status_code >= 500 or error.status_code == 429
    return False


def parse_retry_after(value: str | None) -> float | None:
    """``Retry-After`` as seconds: a number of seconds or an HTTP date; None if absent or unreadable."""
    if not value:
        return None
    v = value.strip()
    try:
        s = float(v)
        return s if math.isfinite(s) and s >= 0 else None
    except ValueError:
        pass
    from email.utils import parsedate_to_datetime  # lazy: 20 ms of import time

    try:
        return max(0.0, parsedate_to_datetime(v).timestamp() - time.time())
    except (TypeError, ValueError, IndexError, OverflowError):
        return None


def transport_error(exc: httpx.TransportError, method: str, url: str) -> TransportError:
    """Our error for an httpx transport failure."""
    if isinstance(exc, httpx.TimeoutException):
        return TimeoutError(f"{method} {url}: no response within the timeout ({type(exc).__name__})")
    if isinstance(exc, httpx.ConnectError | httpx.NetworkError | httpx.RemoteProtocolError):
        return ConnectError(f"{method} {url}: cannot reach the server ({exc or type(exc).__name__}); is it running?")
    return TransportError(f"{method} {url}: {type(exc).__name__}: {exc}")


def status_error(r: httpx.Response) -> HTTPStatusError:
    """Our error for an error response, with the server's message (``docs/api.md`` §Errors)."""
    detail = ""
    try:
        body = r.json()
        if isinstance(body, dict):
            detail = str(body.get("message") or body.get("detail") or body.get("error") or "")
    except (ValueError, UnicodeDecodeError):
        detail = r.text[:300].strip() if r.content else ""
    url = str(r.request.url) if r.request is not None else ""
    return error_for_status(r.status_code, detail, url, parse_retry_after(r.headers.get("Retry-After")))


def json_body(r: httpx.Response, what: str) -> Any:
    """The response's JSON; :class:`ProtocolError` if it is not JSON."""
    try:
        return r.json()
    except (ValueError, UnicodeDecodeError):
        raise ProtocolError(f"{what}: the server's answer is not JSON ({r.headers.get('content-type')})") from None


def check_tile_response(tile: TileId, r: httpx.Response, expected_etag: str | None) -> tuple[bytes, str]:
    """The verified payload and its ETag from a tile response; :class:`IntegrityError` if it fails."""
    payload = r.content
    try:
        verify_tile(payload, expect=tile)
    except TileFormatError as exc:
        raise IntegrityError(f"tile {tile} from {r.request.url}: {exc}") from None
    actual = etag_of(payload)
    sent = r.headers.get("ETag")
    if sent is not None and sent.removeprefix("W/") != actual:
        raise IntegrityError(f"tile {tile}: payload hashes to {actual} but the server's ETag is {sent}")
    if expected_etag is not None and expected_etag != actual:
        raise IntegrityError(f"tile {tile}: payload hashes to {actual} but the manifest says {expected_etag}")
    return payload, actual


# --- regions -----------------------------------------------------------------------------------------


def check_bbox(bbox: Sequence[float]) -> BBox:
    """(min_lon, min_lat, max_lon, max_lat) [deg] as floats, after checking the order."""
    try:
        b = tuple(float(v) for v in bbox)
    except (TypeError, ValueError):
        raise InputError(f"bbox must be four numbers (min_lon, min_lat, max_lon, max_lat), got {bbox!r}") from None
    if len(b) != 4 or not all(math.isfinite(v) for v in b):
        raise InputError(f"bbox must be four finite numbers (min_lon, min_lat, max_lon, max_lat), got {bbox!r}")
    if b[0] > b[2] or b[1] > b[3]:
        raise InputError(f"bbox must have min_lon ≤ max_lon and min_lat ≤ max_lat, got {bbox!r}")
    return b[0], b[1], b[2], b[3]


@dataclass(frozen=True)
class RegionPlan:
    """What a region download has to do, from the manifest and the cache.

    ``tiles`` every tile the archive holds in the box, with ``(size_bytes, etag)``; ``absent`` tiles
    the box covers that the archive does not hold; ``todo`` those missing from the cache or changed.
    """

    dataset: str
    bbox: BBox
    build_id: str | None
    tiles: dict[TileId, tuple[int, str]]
    absent: list[TileId]
    todo: list[TileId]

    @property
    def total_bytes(self) -> int:
        return sum(s for s, _ in self.tiles.values())

    @property
    def todo_bytes(self) -> int:
        return sum(self.tiles[t][0] for t in self.todo)


def plan_region(cache: TileCache, dataset: str, bbox: BBox, manifest: dict[str, Any], *, verify: bool) -> RegionPlan:
    """Compare a manifest (``GET …/tiles?bbox=``) with the cache."""
    try:
        listed = {
            TileId(int(e["z"]), int(e["x"]), int(e["y"])): (int(e["size_bytes"]), str(e["etag"]))
            for e in manifest["tiles"]
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise ProtocolError(f"dataset {dataset!r}: the tile manifest is malformed ({exc!r})") from None
    scheme = cache.scheme(dataset)
    covered = scheme.tiles_for_bbox(*bbox)
    absent = [t for t in covered if t not in listed]
    todo = [t for t in sorted(listed, key=lambda t: (t.y, t.x))
            if not cache.is_current(dataset, t, listed[t][1], verify=verify)]
    return RegionPlan(dataset, bbox, manifest.get("build_id"), listed, absent, todo)


@dataclass
class RegionDownload:
    """What :meth:`Client.download_region` did.

    ``n_tiles`` tiles of the archive in the box (``total_bytes``), of which ``n_fetched``
    (``bytes_fetched``) were downloaded now and ``n_skipped`` were already cached and current;
    ``n_absent`` covered tiles the archive does not hold; ``elapsed_s`` wall time [s].
    """

    dataset: str
    bbox: BBox
    region: str
    n_tiles: int
    n_fetched: int
    n_skipped: int
    n_absent: int
    total_bytes: int
    bytes_fetched: int
    elapsed_s: float
    fetched: list[TileId] = field(default_factory=list, repr=False)


class Progress:
    """Progress on stderr (``progress=True``), a user callback, or nothing (``progress=False``)."""

    def __init__(self, progress: bool | ProgressCallback, total_tiles: int, total_bytes: int, label: str) -> None:
        self.cb = progress if callable(progress) else None
        self.show = progress is True
        self.total_tiles, self.total_bytes, self.label = total_tiles, total_bytes, label
        self.done_tiles = self.done_bytes = 0
        self._last = 0.0
        self._tty = sys.stderr.isatty()

    def say(self, text: str) -> None:
        if self.show:
            print(text, file=sys.stderr, flush=True)

    def step(self, n_bytes: int) -> None:
        self.done_tiles += 1
        self.done_bytes += n_bytes
        if self.cb is not None:
            self.cb(self.done_tiles, self.total_tiles, self.done_bytes, self.total_bytes)
        if self.show and self._tty:
            now = time.monotonic()
            if now - self._last > 0.1 or self.done_tiles == self.total_tiles:
                self._last = now
                print(f"\r{self.label}: {self.done_tiles}/{self.total_tiles} tiles, "
                      f"{mb(self.done_bytes)}/{mb(self.total_bytes)}", end="", file=sys.stderr, flush=True)
                if self.done_tiles == self.total_tiles:
                    print(file=sys.stderr, flush=True)


def mb(n: int) -> str:
    """Bytes as a short human string (kB below 1 MB)."""
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n / 1e3:.1f} kB"


# --- matching on the device --------------------------------------------------------------------------


def as_epochs(epochs: EpochsIn) -> tuple[list[Epoch], bool]:
    """(list of epochs, whether a single epoch was given)."""
    from shadowmatch.core.observations import Epoch

    if isinstance(epochs, Epoch):
        return [epochs], True
    if isinstance(epochs, dict):
        return [Epoch.model_validate(epochs)], True
    out = [e if isinstance(e, Epoch) else Epoch.model_validate(e) for e in epochs]
    return out, False


def config_overrides(scheme: str | None, filter: str | None, config: Any) -> dict[str, Any]:
    """The MatchConfig fields to set, from ``scheme``, ``filter`` and ``config`` (a MatchConfig or a dict)."""
    if config is None:
        over: dict[str, Any] = {}
    elif isinstance(config, dict):
        over = dict(config)
    elif hasattr(config, "model_dump"):
        over = config.model_dump(mode="json", exclude_defaults=True)
    else:
        over = {k: v for k, v in vars(config).items() if not k.startswith("_")}
    if scheme is not None:
        over["scheme"] = scheme.lower()  # 'SS33' as in the paper, 'ss33' as in MatchConfig
    if filter is not None:
        over["filter"] = filter
    return over


def make_config(overrides: dict[str, Any]) -> MatchConfig:
    """A :class:`MatchConfig` with these overrides (imported lazily: matching is optional to import)."""
    from shadowmatch.core.matching import MatchConfig

    try:
        if hasattr(MatchConfig, "model_validate"):
            return MatchConfig.model_validate(overrides)
        return MatchConfig(**overrides)
    except (TypeError, ValueError) as exc:
        raise InputError(f"invalid matching settings {overrides}: {exc}") from None


def search_radius_m(cfg: Any) -> float:
    """The largest distance from the initial fix the matcher may look at [m] (for prefetching)."""
    r = 0.0
    for name in ("radius_m", "along_radius_m", "search_radius_m", "across_radius_m"):
        v = getattr(cfg, name, None)
        if isinstance(v, int | float) and math.isfinite(v):
            r = max(r, float(v))
    return r if r > 0 else 40.0


def tiles_needed(scheme: TileScheme, epochs: Sequence[Epoch], radius_m: float) -> list[TileId]:
    """Tiles within ``radius_m`` (plus two grid spacings) of the epochs' initial fixes: what the core's
    search reads there (:func:`shadowmatch.core.positioning.search_tiles`)."""
    from shadowmatch.core.positioning import search_tiles

    out: set[TileId] = set()
    for e in epochs:
        f = e.fix
        if f is not None:
            out.update(search_tiles(scheme, f.lat_deg, f.lon_deg, radius_m + 2.0))
    return sorted(out, key=lambda t: (t.y, t.x))


def unknown_tiles(cache: TileCache, dataset: str, tiles: Iterable[TileId]) -> list[TileId]:
    """The tiles the cache neither holds nor knows to be absent (tiles decoded in memory count as held)."""
    rest = [t for t in tiles if not cache.in_memory(dataset, t)]
    if not rest:
        return []
    ents = cache.entries(dataset)
    out = []
    for t in rest:
        e = ents.get(t)
        if e is None or (e[0] == "present" and not cache.file_ok(dataset, t, e[2])):
            out.append(t)
    return out


def run_match(cache: TileCache, dataset: str, epochs: list[Epoch], cfg: MatchConfig) -> tuple[list[Fix], set[TileId]]:
    """Match epochs with the cached tiles; returns the fixes and the tiles that were needed but missing."""
    from shadowmatch.core import matching

    src: CachedTiles = cache.source(dataset)
    try:
        if len(epochs) == 1:
            fixes = [matching.match_epoch(epochs[0], src, cfg)]
        else:
            fixes = list(matching.match_epochs(epochs, src, cfg))
    except MatchError:
        if src.missing:
            return [], set(src.missing)
        raise
    return fixes, set(src.missing)


def missing_error(dataset: str, tiles: Iterable[TileId]) -> MissingTilesError:
    return MissingTilesError(dataset, tiles)


def api_key_from_env(api_key: str | None) -> str | None:
    """``api_key``, else ``$SHADOWMATCH_API_KEY``, else None."""
    return api_key if api_key is not None else (os.environ.get("SHADOWMATCH_API_KEY") or None)


def base_headers(api_key: str | None) -> dict[str, str]:
    h = {"User-Agent": USER_AGENT, "Accept": "application/json"}
    if api_key:
        h["X-API-Key"] = api_key
    return h


def make_timeout(timeout: float | httpx.Timeout | None) -> httpx.Timeout:
    if isinstance(timeout, httpx.Timeout):
        return timeout
    t = DEFAULT_TIMEOUT_S if timeout is None else float(timeout)
    return httpx.Timeout(t, connect=min(t, 10.0))


def dataset_path(dataset: str) -> str:
    return f"/v1/datasets/{check_dataset_id(dataset)}"


def tile_path(dataset: str, t: TileId) -> str:
    return f"{dataset_path(dataset)}/tiles/{int(t[0])}/{int(t[1])}/{int(t[2])}"


def match_body(dataset: str | None, epoch: Epoch, overrides: dict[str, Any]) -> dict[str, Any]:
    body: dict[str, Any] = {"epoch": json.loads(epoch.model_dump_json(exclude_none=True))}
    if dataset is not None:
        body["dataset"] = check_dataset_id(dataset)
    if overrides:
        body["config"] = overrides
    return body


def batch_body(dataset: str | None, epochs: list[Epoch], overrides: dict[str, Any]) -> dict[str, Any]:
    body: dict[str, Any] = {"epochs": [json.loads(e.model_dump_json(exclude_none=True)) for e in epochs]}
    if dataset is not None:
        body["dataset"] = check_dataset_id(dataset)
    if overrides:
        body["config"] = overrides
    return body


def parse_fix(data: Any, what: str) -> Fix:
    from shadowmatch.core.fix import Fix

    try:
        return Fix.model_validate(data)
    except ValueError as exc:
        raise ProtocolError(f"{what}: the server's fix does not parse: {exc}") from None


def parse_fixes(data: Any, what: str) -> list[Fix]:
    if not isinstance(data, dict) or not isinstance(data.get("fixes"), list):
        raise ProtocolError(f"{what}: expected {{'fixes': [...]}} from the server")
    return [parse_fix(f, what) for f in data["fixes"]]
