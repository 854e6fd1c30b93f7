"""Fixtures for matching tests: a small generated street-canyon archive (no shared data needed)."""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.core.archive import ArchiveReader
from shadowmatch.evaluation.toyworld import build_box_archive, street_canyon

LAT0, LON0 = 22.30, 114.17


@pytest.fixture(scope="session")
def canyon_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A north–south street, 20 m wide, between two rows of 30 m deep blocks of different heights;
    archive of ±40 m about (22.30 N, 114.17 E), 1 m grid, several tiles."""
    boxes, _ = street_canyon(width_m=20.0, length_m=100.0, depth_m=30.0)
    return build_box_archive(tmp_path_factory.mktemp("arch") / "canyon.pmtiles", LAT0, LON0, boxes, extent_m=40.0)


@pytest.fixture(scope="session")
def canyon(canyon_path: Path) -> ArchiveReader:
    return ArchiveReader(canyon_path)
