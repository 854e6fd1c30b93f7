"""The cache index stays small and counts in the budget (reliability issue, item 5: the SQLite index in
autocommit wrote a WAL larger than the tiles, 61 absent-tile marks added 754 KB, and the byte budget
ignored the index)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from shadowmatch.client import Client, TileCache
from shadowmatch.client._cache._index import WAL_SIZE_LIMIT_BYTES
from shadowmatch.core.match.candidates import bbox_about
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.core.tiles.tiling import TileId

from .conftest import DATASET, Toy


def _wal(root: Path) -> int:
    p = root / "index.sqlite3-wal"
    return p.stat().st_size if p.exists() else 0


def _meta(toy: Toy) -> dict[str, int]:
    with ArchiveReader(toy.path) as ar:
        return {"zoom": ar.scheme.zoom, "points_per_side": ar.scheme.points_per_side}


def test_absent_marks_are_one_transaction(tmp_path: Path, toy: Toy) -> None:
    with TileCache(tmp_path) as cache:
        cache.set_dataset_info(DATASET, _meta(toy))
        cache.checkpoint()
        before = _wal(tmp_path)
        cache.mark_absent(DATASET, [TileId(20, 1000 + i, 2000) for i in range(500)])
        grown = _wal(tmp_path) - before
        assert len(cache.entries(DATASET)) == 500
        # one transaction: the pages the rows fill, not a dozen KB per row (500 rows took 4 MB before)
        assert grown < 150_000, grown
        cache.checkpoint()
        assert _wal(tmp_path) == 0


def test_a_download_leaves_an_index_smaller_than_its_tiles(live_server, toy: Toy, tmp_path: Path) -> None:
    big = bbox_about(toy.lat_deg, toy.lon_deg, 400.0)  # the toy's tiles and hundreds of absent ones
    peak = [0]

    def sample(*_a: object) -> None:
        peak[0] = max(peak[0], _wal(tmp_path))

    with Client(live_server.url, cache_dir=tmp_path) as c:
        r = c.download_region(DATASET, big, progress=sample)
        assert r.n_absent > 300 and r.n_fetched > 10
        assert _wal(tmp_path) == 0, "the download ends with the WAL checkpointed"
        index = c.cache.index_bytes()
        assert index < r.total_bytes, (index, r.total_bytes)
        assert c.cache.disk_bytes() == c.cache.total_bytes() + index
        assert c.download_region(DATASET, big, progress=False).n_fetched == 0
    # while it ran, SQLite's own checkpoints kept the WAL near its limit (it reached 4 MB before)
    assert peak[0] <= WAL_SIZE_LIMIT_BYTES + 64 * 1024, peak[0]
    assert not (tmp_path / "index.sqlite3-wal").exists() or _wal(tmp_path) == 0


def test_budget_counts_the_index(tmp_path: Path, toy: Toy) -> None:
    with ArchiveReader(toy.path) as ar:
        items = list(ar.iter_payloads())[:8]
    payload = sum(len(p) for _, p in items)
    with TileCache(tmp_path, max_bytes=None) as probe:  # the index of these rows, measured
        probe.set_dataset_info(DATASET, _meta(toy))
        for t, p in items:
            probe.put(DATASET, t, p)
        probe.checkpoint()
        index = probe.index_bytes()
    assert index > 0
    budget = payload + index // 2  # the tiles fit, the tiles and the index do not
    root = tmp_path / "c"
    with TileCache(root, max_bytes=budget) as cache:
        cache.set_dataset_info(DATASET, _meta(toy))
        for t, p in items:
            cache.put(DATASET, t, p)
        assert cache.total_bytes() <= budget < cache.disk_bytes()
        freed = cache.enforce_budget()
        assert freed > 0 and cache.disk_bytes() <= budget, (freed, cache.disk_bytes(), budget)
        assert cache.payload_budget() == budget - cache.index_bytes()


def test_a_region_refused_when_tiles_and_index_exceed_the_budget(live_server, toy: Toy, tmp_path: Path) -> None:
    from shadowmatch.client import CacheError

    with Client(live_server.url, cache_dir=tmp_path / "probe") as c:
        total = c.download_region(DATASET, toy.bbox, progress=False).total_bytes
    with Client(live_server.url, cache_dir=tmp_path / "small", cache_max_bytes=total + 1000) as c:
        c.cache.set_dataset_info(DATASET, _meta(toy))  # the index exists now: more than 1,000 bytes of it
        with pytest.raises(CacheError, match="budget"):
            c.download_region(DATASET, toy.bbox, progress=False)
    assert os.path.exists(tmp_path / "small")
