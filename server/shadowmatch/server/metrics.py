"""Prometheus metrics, one :class:`CollectorRegistry` per app (tests create several apps in one process).

Series are listed in ``docs/api.md`` §/metrics.
"""

from __future__ import annotations

import bisect
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from prometheus_client import (
    GC_COLLECTOR,
    PLATFORM_COLLECTOR,
    PROCESS_COLLECTOR,
    CollectorRegistry,
    Counter,
    Histogram,
    Info,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

__all__ = ["CONTENT_TYPE", "Metrics"]

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"

_FLUSH_EVERY = 512
"""Requests counted between two flushes into the prometheus series (besides the flush before each scrape)."""
_LATENCY_BUCKETS_S = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)


class _CacheCollector(Collector):
    """Reads the decoded-tile LRU counters of every archive when scraped."""

    def __init__(self, source: Callable[[], Iterable[tuple[str, Any]]]) -> None:
        self._source = source

    def collect(self) -> Iterator[Any]:
        hits = CounterMetricFamily("shadowmatch_tile_cache_hits", "decoded-tile LRU hits", labels=["dataset"])
        misses = CounterMetricFamily("shadowmatch_tile_cache_misses", "decoded-tile LRU misses (decodes)",
                                     labels=["dataset"])
        n_tiles = GaugeMetricFamily("shadowmatch_dataset_tiles", "tiles in each served archive", labels=["dataset"])
        for ident, reader in self._source():
            hits.add_metric([ident], float(reader.cache_hits))
            misses.add_metric([ident], float(reader.cache_misses))
            n_tiles.add_metric([ident], float(len(reader)))
        yield hits
        yield misses
        yield n_tiles


class _ReloadCollector(Collector):
    """Archives added, replaced, removed and refused by hot reloads (``DatasetRegistry.reloads``)."""

    def __init__(self, source: Callable[[], dict[str, int]]) -> None:
        self._source = source

    def collect(self) -> Iterator[Any]:
        c = CounterMetricFamily("shadowmatch_archive_reloads", "archives changed by hot reloads, by change",
                                labels=["change"])
        for change, n in sorted(self._source().items()):
            c.add_metric([change], float(n))
        yield c


def _build_info() -> dict[str, str]:
    import platform
    from importlib import metadata

    parts = []
    for part in ("core", "client", "server", "worker", "tools"):
        try:
            metadata.version(f"shadowmatch-{part}")
            parts.append(part)
        except metadata.PackageNotFoundError:
            pass
    try:
        version = metadata.version("shadowmatch-server")
    except metadata.PackageNotFoundError:
        try:
            version = metadata.version("shadowmatch")  # the development install of every part
            parts = parts or ["all"]
        except metadata.PackageNotFoundError:
            version = "unknown"
    return {"version": version, "parts": ",".join(parts), "python": platform.python_version()}


class Metrics:
    """The app's metrics. ``datasets`` gives (id, ArchiveReader) pairs for the cache collector."""

    def __init__(self, datasets: Callable[[], Iterable[tuple[str, Any]]],
                 reloads: Callable[[], dict[str, int]] | None = None) -> None:
        r = self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "shadowmatch_http_requests", "HTTP requests by route template and status",
            ["method", "route", "status"], registry=r,
        )
        self.latency = Histogram(
            "shadowmatch_http_request_duration_seconds", "HTTP request latency [s]", ["method", "route"],
            buckets=_LATENCY_BUCKETS_S, registry=r,
        )
        self.tiles_served = Counter(
            "shadowmatch_tiles_served", "tile GETs by dataset and result", ["dataset", "result"], registry=r
        )
        self.tile_bytes = Counter(
            "shadowmatch_tile_bytes_served", "tile payload bytes sent", ["dataset"], registry=r
        )
        self.match_latency = Histogram(
            "shadowmatch_match_duration_seconds", "matching time per request [s]: waiting for a matching thread plus matching",
            ["endpoint"], buckets=_LATENCY_BUCKETS_S, registry=r,
        )
        self.match_epochs = Counter(
            "shadowmatch_match_epochs", "epochs matched by outcome", ["outcome"], registry=r
        )
        self.rate_limited = Counter("shadowmatch_rate_limited", "requests refused by the rate limit", registry=r)
        r.register(_CacheCollector(datasets))
        if reloads is not None:
            r.register(_ReloadCollector(reloads))
        # the process (CPU, resident and virtual memory, open files, start time), the Python runtime and its
        # garbage collector, from prometheus_client's own collectors; and what is running (build info)
        for collector in (PROCESS_COLLECTOR, PLATFORM_COLLECTOR, GC_COLLECTOR):
            r.register(collector)
        Info("shadowmatch_build", "the running shadowmatch: version, installed parts, Python", registry=r).info(
            _build_info())

        self._req_children: dict[tuple[str, str, int], tuple[Any, Any]] = {}
        self._tile_children: dict[tuple[str, str], tuple[Any, Any]] = {}
        # Per-request series are counted in plain numbers and added to the prometheus series in batches (every
        # _FLUSH_EVERY requests, and before every scrape): a prometheus inc/observe takes a lock each, and
        # five of them cost as much as the rest of a tile GET's fast path.
        self._lock = threading.Lock()
        self._req_pending: dict[tuple[str, str, int], list[Any]] = {}
        self._tile_pending: dict[tuple[str, str], list[int]] = {}
        self._n_pending = 0

    def request_done(self, method: str, route: str, status: int, duration_s: float) -> None:
        """Count one request and observe its latency."""
        b = bisect.bisect_left(_LATENCY_BUCKETS_S, duration_s)  # the bucket whose upper bound holds it (le)
        key = (method, route, status)
        with self._lock:
            p = self._req_pending.get(key)
            if p is None:
                p = self._req_pending[key] = [0, 0.0, [0] * (len(_LATENCY_BUCKETS_S) + 1)]
            p[0] += 1
            p[1] += duration_s
            p[2][b] += 1
            self._n_pending += 1
            full = self._n_pending >= _FLUSH_EVERY
        if full:
            self.flush()

    def tile_served(self, dataset: str, result: str, n_bytes: int = 0) -> None:
        """Count one tile GET (``result``: '200', '304', '404') and the bytes sent."""
        key = (dataset, result)
        with self._lock:
            p = self._tile_pending.get(key)
            if p is None:
                p = self._tile_pending[key] = [0, 0]
            p[0] += 1
            p[1] += n_bytes

    def flush(self) -> None:
        """Add the counts kept since the last flush to the prometheus series."""
        with self._lock:
            reqs, self._req_pending = self._req_pending, {}
            tiles, self._tile_pending = self._tile_pending, {}
            self._n_pending = 0
        for key, (n, total_s, buckets) in reqs.items():
            c = self._req_children.get(key)
            if c is None:
                method, route, status = key
                c = (self.requests.labels(method, route, str(status)), self.latency.labels(method, route))
                self._req_children[key] = c
            c[0].inc(n)
            hist = c[1]
            if hasattr(hist, "_buckets") and hasattr(hist, "_sum") and len(hist._buckets) == len(buckets):
                hist._sum.inc(total_s)
                for i, k in enumerate(buckets):
                    if k:
                        hist._buckets[i].inc(k)
            else:  # another prometheus_client inside: one observation per request, at the bucket's bound
                bounds = (*_LATENCY_BUCKETS_S, float("inf"))
                for i, k in enumerate(buckets):
                    for _ in range(k):
                        hist.observe(min(bounds[i], total_s / n))
        for key, (n, n_bytes) in tiles.items():
            t = self._tile_children.get(key)
            if t is None:
                t = (self.tiles_served.labels(*key), self.tile_bytes.labels(key[0]))
                self._tile_children[key] = t
            t[0].inc(n)
            if n_bytes:
                t[1].inc(n_bytes)

    def render(self) -> bytes:
        """The Prometheus text exposition of this app's registry (pending counts flushed first)."""
        self.flush()
        return generate_latest(self.registry)
