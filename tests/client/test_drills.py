"""Fault drill: the disk fills during a region download. The client stops with a clear ``CacheError``,
nothing half-written is visible (every tile file under its name verifies, the index names only those,
no temporary file is left), and a rerun once there is room completes.

The full disk is real: a small tmpfs (:func:`tests.support.disk.small_disk`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.client import CacheError, Client, TileCache
from shadowmatch.core.tiles.tileformat import verify_tile
from shadowmatch.core.tiles.tiling import TileId
from tests.support.disk import small_disk

from .conftest import DATASET, Toy


def _nothing_half_written(root: Path) -> int:
    """Every tile file verifies and is indexed as present; no temporary file remains. Returns the count."""
    files = sorted((root / DATASET).rglob("*.smt")) if (root / DATASET).exists() else []
    for p in files:
        verify_tile(p.read_bytes(), expect=TileId(int(p.parts[-3]), int(p.parts[-2]), int(p.stem)))
    assert not list((root / "tmp").iterdir()), list((root / "tmp").iterdir())
    with TileCache(root) as cache:
        present = {t for t, e in cache.entries(DATASET).items() if e[0] == "present"}
        for t in present:  # the index names no file that is missing or wrong
            assert cache.get_payload(DATASET, t) is not None
    assert present <= {TileId(int(p.parts[-3]), int(p.parts[-2]), int(p.stem)) for p in files}
    return len(files)


@pytest.mark.slow
def test_disk_fills_during_a_download(live_server, toy: Toy, tmp_path: Path) -> None:
    mnt = tmp_path / "disk"
    with small_disk(mnt, 112 * 1024) as resize:
        root = mnt / "cache"
        with Client(live_server.url, cache_dir=root, max_workers=2) as c, pytest.raises(CacheError) as ei:
            c.download_region(DATASET, toy.bbox, progress=False)
        msg = str(ei.value)
        assert "No space left on device" in msg or "disk is full" in msg, msg
        n_before = _nothing_half_written(root)
        assert n_before < toy.n_tiles
        resize(8 * 1024 * 1024)  # room again
        with Client(live_server.url, cache_dir=root) as c:
            r = c.download_region(DATASET, toy.bbox, progress=False)
        assert r.n_tiles == r.n_fetched + r.n_skipped and _nothing_half_written(root) == r.n_tiles
