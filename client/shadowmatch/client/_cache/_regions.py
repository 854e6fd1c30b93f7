"""Cached regions: a dataset and a lon/lat box that a download covered, and how much of it is on disk."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

from shadowmatch.client._cache._store import TileStore
from shadowmatch.client.errors import CacheError
from shadowmatch.core.bbox import BBox
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["BBox", "Region", "add_region", "list_regions", "region_name", "tiles_only_in"]


"""(min_lon, min_lat, max_lon, max_lat) [deg]."""


@dataclass(frozen=True)
class Region:
    """A cached region: a dataset and a lon/lat box [deg], with how much of it is on disk.

    ``n_tiles`` tiles cover the box; ``n_cached`` are on disk (``n_absent`` more are known to be
    absent from the dataset); ``bytes`` the cached payloads' size; times are Unix seconds.
    """

    name: str
    dataset: str
    bbox: BBox
    n_tiles: int
    n_cached: int
    n_absent: int
    bytes: int
    created: float
    last_sync: float

    @property
    def complete(self) -> bool:
        """Every tile of the box is cached or known absent."""
        return self.n_cached + self.n_absent >= self.n_tiles


def region_name(dataset: str, bbox: Sequence[float]) -> str:
    """The default name of a region: ``dataset:min_lon,min_lat,max_lon,max_lat`` (6 decimals)."""
    return f"{dataset}:" + ",".join(f"{float(v):.6f}" for v in bbox)


def add_region(cache: TileStore, dataset: str, bbox: Sequence[float], name: str | None) -> str:
    """Record (or refresh) a region; returns its name."""
    b = tuple(float(v) for v in bbox)
    if len(b) != 4:
        raise CacheError(f"bbox must be (min_lon, min_lat, max_lon, max_lat), got {bbox!r}")
    name = name or region_name(dataset, b)
    cache.index.put_region(name, dataset, b, time.time())
    return name


def list_regions(cache: TileStore) -> list[Region]:
    """The cached regions, by name, with how much of each is on disk."""
    out = []
    for name, d, bbox, created, last in cache.index.regions():
        ents = cache.entries(d)
        try:
            tiles = cache.scheme(d).tiles_for_bbox(*bbox)
        except CacheError:
            tiles = []
        got = [ents[t] for t in tiles if t in ents]
        out.append(Region(
            name=name, dataset=d, bbox=bbox, n_tiles=len(tiles),
            n_cached=sum(1 for s in got if s[0] == "present"),
            n_absent=sum(1 for s in got if s[0] == "absent"),
            bytes=sum(s[2] for s in got), created=created, last_sync=last,
        ))
    return out


def tiles_only_in(cache: TileStore, name: str) -> tuple[str, list[TileId]]:
    """(dataset, the tiles of region ``name`` that no other region of its dataset covers)."""
    found = cache.index.region(name)
    if found is None:
        known = ", ".join(r.name for r in list_regions(cache)) or "none"
        raise CacheError(f"no cached region named {name!r} (cached regions: {known})")
    d, bbox = found
    scheme = cache.scheme(d)
    mine = set(scheme.tiles_for_bbox(*bbox))
    others: set[TileId] = set()
    for b in cache.index.region_bboxes(d, besides=name):
        others.update(scheme.tiles_for_bbox(*b))
    return d, sorted(mine - others)
