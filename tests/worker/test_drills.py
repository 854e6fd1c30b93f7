"""Fault drill: the disk fills during a build, while tiles are staged or while the archive is packed.
The build stops with a clear ArchiveError saying the disk is full; nothing half-written is visible (no
archive, no temporary file, every staged tile verifies); a rerun once there is room resumes and writes
the same bytes as an uninterrupted build. The full disk is a real tmpfs
(:func:`tests.support.disk.small_disk`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.core.errors import ArchiveError
from shadowmatch.core.tiles.tileformat import verify_tile
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.worker.build import build_archive
from tests.support.disk import small_disk
from tests.worker.skymask_models import prism_model


@pytest.fixture(scope="module")
def model():
    return prism_model(seed=0, n=12, extent_m=60.0, ground_h_m=2.0)


@pytest.fixture(scope="module")
def reference(model, tmp_path_factory: pytest.TempPathFactory) -> bytes:
    out = tmp_path_factory.mktemp("ref") / "city.pmtiles"
    build_archive(model, out, workers=1, progress=False)
    return out.read_bytes()


def _nothing_half_written(root: Path, out: Path) -> int:
    assert not out.exists()
    leftovers = [p.name for p in root.rglob("*") if ".tmp" in p.name]
    assert not leftovers, leftovers
    staged = sorted((root / f"{out.name}.staging").glob("*.tile"))
    for p in staged:
        z, x, y = (int(v) for v in p.name.split(".")[0].split("-"))
        data = p.read_bytes()
        if data:
            verify_tile(data, expect=TileId(z, x, y))
    return len(staged)


@pytest.mark.slow
@pytest.mark.parametrize("room", [0.4, 1.6], ids=["while-staging", "while-packing"])
def test_disk_fills_during_a_build(model, reference: bytes, tmp_path: Path, room: float) -> None:
    """``room``: the disk's size as a multiple of the archive's (staged tiles take about one archive, the
    packer's spool another and the archive a third)."""
    mnt = tmp_path / "disk"
    with small_disk(mnt, int(room * len(reference))) as resize:
        out = mnt / "city.pmtiles"
        with pytest.raises(ArchiveError, match="the disk is full") as err:
            build_archive(model, out, workers=1, progress=False)
        assert ("stage" in str(err.value)) == (room < 1.0), err.value
        n_staged = _nothing_half_written(mnt, out)
        assert n_staged > 0
        resize(4 * len(reference) + (1 << 20))
        build_archive(model, out, workers=1, progress=False)
        assert out.read_bytes() == reference
        assert not (mnt / f"{out.name}.staging").exists()
