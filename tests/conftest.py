"""Shared fixtures: where the real public data lives (``../shared/data`` or ``$SHADOWMATCH_DATA``)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

__all__ = ["REPO", "require", "shared_data_dir"]

REPO = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path:
    """``$SHADOWMATCH_DATA`` if set, else ``../shared/data`` beside this checkout (it may not exist)."""
    env = os.environ.get("SHADOWMATCH_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The real-data folder; the test skips cleanly when it is absent."""
    d = shared_data_dir()
    if not d.is_dir():
        pytest.skip(f"real data not found at {d} (set SHADOWMATCH_DATA to its folder)")
    return d


def require(path: Path) -> Path:
    """``path`` if it exists, else skip the calling test with the reason."""
    if not path.exists():
        pytest.skip(f"missing data file {path}")
    return path


@pytest.fixture(scope="session")
def canyon_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A generated north–south street canyon archive (tests/support/canyon.py): no shared data needed."""
    from tests.support.canyon import build_canyon_archive

    return build_canyon_archive(tmp_path_factory.mktemp("arch"))


@pytest.fixture(scope="session")
def canyon(canyon_path: Path):
    from shadowmatch.core.tiles.archive import ArchiveReader

    return ArchiveReader(canyon_path)
