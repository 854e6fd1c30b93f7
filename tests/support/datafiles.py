"""Fixtures for the GNSS-input tests: file lists from the shared data folder, read once per session."""

from __future__ import annotations

from pathlib import Path

from tests.conftest import shared_data_dir

DATA = shared_data_dir()
_SKIP_NAMES = {"LICENSE", "LICENSE.txt", "COPYING"}


def data_files(sub: str) -> list[Path]:
    """Every data file under ``DATA/sub`` (licence files excluded), or [] when the folder is absent."""
    root = DATA / sub
    if not root.is_dir():
        return []
    return sorted(p for p in root.rglob("*") if p.is_file() and p.name not in _SKIP_NAMES)


def ids(paths: list[Path]) -> list[str]:
    return [str(p.relative_to(DATA)) for p in paths]
