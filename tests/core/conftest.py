"""Fixtures for the core's matching tests: the generated canyon archive."""

from __future__ import annotations

from pathlib import Path

import pytest

from shadowmatch.core.archive import ArchiveReader
from tests.support.canyon import build_canyon_archive


@pytest.fixture(scope="session")
def canyon_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_canyon_archive(tmp_path_factory.mktemp("arch"))


@pytest.fixture(scope="session")
def canyon(canyon_path: Path) -> ArchiveReader:
    return ArchiveReader(canyon_path)
