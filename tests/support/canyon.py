"""A small generated street-canyon archive (no shared data needed), for the core's and the tools' tests."""

from __future__ import annotations

from pathlib import Path

from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.fix import Fix
from tests.support.toyworld import build_box_archive, street_canyon

__all__ = ["LAT0", "LON0", "build_canyon_archive", "canyon_cross_m", "canyon_latlon"]

LAT0, LON0 = 22.30, 114.17


def canyon_latlon(east_m: float, north_m: float) -> tuple[float, float]:
    """(lat, lon) [deg] of an (east, north) offset [m] from the canyon's origin."""
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, LAT0, LON0, 0.0)
    return float(lat), float(lon)


def canyon_cross_m(fix: Fix, lat: float, lon: float) -> float:
    """The fix's cross-street error [m] against (lat, lon): the canyon runs north, so east."""
    de, _, _ = geodetic_to_enu(fix.lat_deg, fix.lon_deg, 0.0, lat, lon, 0.0)
    return float(de)


def build_canyon_archive(folder: Path) -> Path:
    """A north–south street, 20 m wide, between two rows of 30 m deep blocks of different heights;
    archive of ±40 m about (22.30 N, 114.17 E), 1 m grid, several tiles."""
    boxes, _ = street_canyon(width_m=20.0, length_m=100.0, depth_m=30.0)
    return build_box_archive(folder / "canyon.pmtiles", LAT0, LON0, boxes, extent_m=40.0)
