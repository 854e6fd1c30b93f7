"""Shared fixtures: where the real public data lives (``../shared/data`` or ``$SHADOWMATCH_DATA``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.core.datapaths import shared_data_dir

__all__ = ["REPO", "require", "shared_data_dir"]

REPO = Path(__file__).resolve().parents[1]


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
