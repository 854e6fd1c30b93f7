"""Prometheus metrics, one :class:`CollectorRegistry` per app (tests create several apps in one process).

Series are listed in ``docs/api.md`` §/metrics.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

__all__ = ["CONTENT_TYPE", "Metrics"]

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"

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


class Metrics:
    """The app's metrics. ``datasets`` gives (id, ArchiveReader) pairs for the cache collector."""

    def __init__(self, datasets: Callable[[], Iterable[tuple[str, Any]]]) -> None:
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

        self._req_children: dict[tuple[str, str, int], tuple[Any, Any]] = {}
        self._tile_children: dict[tuple[str, str], tuple[Any, Any]] = {}

    def request_done(self, method: str, route: str, status: int, duration_s: float) -> None:
        """Count one request and observe its latency (label children cached: ``labels()`` is slow)."""
        key = (method, route, status)
        c = self._req_children.get(key)
        if c is None:
            c = (self.requests.labels(method, route, str(status)), self.latency.labels(method, route))
            self._req_children[key] = c
        c[0].inc()
        c[1].observe(duration_s)

    def tile_served(self, dataset: str, result: str, n_bytes: int = 0) -> None:
        """Count one tile GET (``result``: '200', '304', '404') and the bytes sent."""
        key = (dataset, result)
        c = self._tile_children.get(key)
        if c is None:
            c = (self.tiles_served.labels(dataset, result), self.tile_bytes.labels(dataset))
            self._tile_children[key] = c
        c[0].inc()
        if n_bytes:
            c[1].inc(n_bytes)

    def render(self) -> bytes:
        """The Prometheus text exposition of this app's registry."""
        return generate_latest(self.registry)
