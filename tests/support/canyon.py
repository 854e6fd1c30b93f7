"""A small generated street-canyon archive (no shared data needed), for the core's and the tools' tests."""

from __future__ import annotations

from pathlib import Path

from tests.support.toyworld import build_box_archive, street_canyon

__all__ = ["LAT0", "LON0", "build_canyon_archive"]

LAT0, LON0 = 22.30, 114.17


def build_canyon_archive(folder: Path) -> Path:
    """A north–south street, 20 m wide, between two rows of 30 m deep blocks of different heights;
    archive of ±40 m about (22.30 N, 114.17 E), 1 m grid, several tiles."""
    boxes, _ = street_canyon(width_m=20.0, length_m=100.0, depth_m=30.0)
    return build_box_archive(folder / "canyon.pmtiles", LAT0, LON0, boxes, extent_m=40.0)
