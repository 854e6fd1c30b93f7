"""Planning a region download from the server's manifest and the cache, and its outcome."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from shadowmatch.client._cache import BBox, TileCache
from shadowmatch.client.errors import CacheError, ProtocolError
from shadowmatch.core.bbox import format_bbox
from shadowmatch.core.sizes import mb
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["RegionDownload", "RegionPlan", "bbox_param", "plan_region"]


def bbox_param(bbox: BBox) -> dict[str, str]:
    """The manifest's query: ``bbox=min_lon,min_lat,max_lon,max_lat`` (shortest exact decimals)."""
    return {"bbox": format_bbox(bbox)}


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

    @property
    def todo_etags(self) -> dict[TileId, str]:
        """The manifest's ETag of each tile to fetch."""
        return {t: self.tiles[t][1] for t in self.todo}

    @property
    def todo_sizes(self) -> dict[TileId, int]:
        """The manifest's ``size_bytes`` of each tile to fetch: the most its answer may hold."""
        return {t: self.tiles[t][0] for t in self.todo}

    def check_budget(self, budget: int | None) -> None:
        """:class:`CacheError` if the region does not fit a cache of ``budget`` bytes (None: no limit)."""
        if budget is not None and self.total_bytes > budget:
            raise CacheError(
                f"region of {self.dataset!r} needs {mb(self.total_bytes)}, more than the cache's budget of "
                f"{mb(budget)}; pick a smaller bbox or a larger cache_max_bytes"
            )

    def summary(self) -> str:
        """What the download will do, in one line (said before it starts)."""
        return (
            f"{self.dataset}: {len(self.tiles)} tiles ({mb(self.total_bytes)}) in the region; "
            f"{len(self.tiles) - len(self.todo)} already cached; fetching {len(self.todo)} tiles "
            f"({mb(self.todo_bytes)})"
        )


def plan_region(cache: TileCache, dataset: str, bbox: BBox, manifest: dict[str, Any], *, verify: bool) -> RegionPlan:
    """Compare a manifest (``GET …/tiles?bbox=``) with the cache."""
    try:
        listed = {
            TileId(int(e["z"]), int(e["x"]), int(e["y"])): (int(e["size_bytes"]), str(e["etag"]))
            for e in manifest["tiles"]
        }
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # OverflowError: int() of an infinite size
        raise ProtocolError(f"dataset {dataset!r}: the tile manifest is malformed ({str(exc)[:200]!r})") from None
    bad = next((t for t, (size, _) in listed.items() if size < 0), None)
    if bad is not None:
        raise ProtocolError(f"dataset {dataset!r}: the tile manifest gives tile {bad} a negative size")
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
