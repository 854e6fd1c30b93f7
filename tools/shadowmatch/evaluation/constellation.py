"""Satellite geometry for the simulator: a deterministic synthetic constellation, or broadcast ephemerides.

:func:`synthetic_sky` places circular Walker constellations like GPS (24/6/1 at 55°, a = 26,560 km),
Galileo (24/3/1 at 56°, 29,600 km) and BeiDou MEO (24/3/1 at 55°, 27,906 km) in an Earth-fixed frame
rotating at the WGS84 rate, so the demo needs no data; it is deterministic in time.
:func:`broadcast_sky` uses RINEX navigation files through :mod:`shadowmatch.core.gnss.navdata` (no optional
dependencies). Both return azimuth and elevation through :func:`shadowmatch.core.geodesy.az_el_deg`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.geodesy import az_el_deg, geodetic_to_ecef
from shadowmatch.core.obs.observations import Constellation

__all__ = ["SkyGeometry", "broadcast_sky", "synthetic_sky"]

OMEGA_E = 7.2921151467e-5  # Earth rotation [rad/s]
GM = 3.986004418e14  # [m³/s²]

# (system, number of satellites, planes, phasing f, inclination [deg], semi-major axis [m], RAAN offset [deg])
_WALKERS: tuple[tuple[Constellation, int, int, int, float, float, float], ...] = (
    (Constellation.GPS, 24, 6, 1, 55.0, 26_560_000.0, 0.0),
    (Constellation.GALILEO, 24, 3, 1, 56.0, 29_600_000.0, 20.0),
    (Constellation.BEIDOU, 24, 3, 1, 55.0, 27_906_000.0, 40.0),
)


@dataclass(frozen=True)
class SkyGeometry:
    """Satellites at one instant: ``system`` (n,) Constellation, ``prn`` (n,) int, ``az_deg``,
    ``el_deg`` (n,) float64 as seen from the receiver."""

    system: list[Constellation]
    prn: NDArray[np.int64]
    az_deg: F64
    el_deg: F64


def _walker_ecef(t_s: float) -> tuple[list[Constellation], NDArray[np.int64], F64]:
    systems: list[Constellation] = []
    prns: list[int] = []
    pos: list[F64] = []
    for sys, n, planes, f, inc_deg, a, raan0 in _WALKERS:
        per = n // planes
        mean_motion = math.sqrt(GM / a**3)
        inc = math.radians(inc_deg)
        for k in range(n):
            p, s = divmod(k, per)
            raan = math.radians(raan0 + 360.0 * p / planes)
            m = 2 * math.pi * (s / per + f * p / n) + mean_motion * t_s
            xo, yo = a * math.cos(m), a * math.sin(m)
            # orbital plane → inertial: rotate by inclination (x axis) then RAAN (z axis)
            x1, y1, z1 = xo, yo * math.cos(inc), yo * math.sin(inc)
            th = raan - OMEGA_E * t_s  # Earth-fixed: subtract Earth rotation
            x = x1 * math.cos(th) - y1 * math.sin(th)
            y = x1 * math.sin(th) + y1 * math.cos(th)
            pos.append(np.array([x, y, z1]))
            systems.append(sys)
            prns.append(k + 1)
    return systems, np.array(prns, dtype=np.int64), np.array(pos)


def synthetic_sky(gps_millis: float, lat_deg: float, lon_deg: float, h_m: float = 0.0) -> SkyGeometry:
    """The synthetic constellation seen from (lat, lon, h) at a GPS time [ms]; satellites above
    the horizon only."""
    systems, prn, pos = _walker_ecef(gps_millis / 1000.0)
    rx = np.array(geodetic_to_ecef(lat_deg, lon_deg, h_m), dtype=np.float64)
    az, el = az_el_deg(rx, pos)
    up = el > 0.0
    return SkyGeometry([s for s, u in zip(systems, up, strict=True) if u], prn[up], az[up], el[up])


class _NavSky:
    def __init__(self, nav_paths: Sequence[str | Path]) -> None:
        from shadowmatch.core.gnss.navdata import read_nav

        self.nav: Any = read_nav([str(p) for p in nav_paths])
        rows: list[tuple[str, int]] = []
        for s, tab in self.nav.kepler.items():
            for p in np.unique(tab["prn"]).astype(int):
                rows.append((s, int(p)))
        if self.nav.glonass and self.nav.glonass.get("prn") is not None:
            for p in np.unique(self.nav.glonass["prn"]).astype(int):
                rows.append(("R", int(p)))
        self.sys = np.array([r[0] for r in rows])
        self.prn = np.array([r[1] for r in rows], dtype=np.int64)

    def sky(self, gps_millis: float, lat_deg: float, lon_deg: float, h_m: float) -> SkyGeometry:
        from shadowmatch.core.gnss.orbits import sat_pos_clk

        t_week = np.full(len(self.prn), gps_millis / 1000.0)
        pos, _, _, valid = sat_pos_clk(self.nav, self.sys, self.prn, t_week)
        rx = np.array(geodetic_to_ecef(lat_deg, lon_deg, h_m), dtype=np.float64)
        az, el = az_el_deg(rx, np.where(valid[:, None], pos, 0.0))
        ok = valid & (el > 0.0)
        syss = [Constellation(s) for s in self.sys[ok]]
        return SkyGeometry(syss, self.prn[ok], az[ok], el[ok])


_NAV_CACHE: dict[tuple[str, ...], _NavSky] = {}


def broadcast_sky(
    nav_paths: Sequence[str | Path], gps_millis: float, lat_deg: float, lon_deg: float, h_m: float = 0.0
) -> SkyGeometry:
    """Satellites from broadcast ephemerides (RINEX navigation files) at a GPS time [ms].

    The navigation data is read once.
    """
    key = tuple(sorted(str(p) for p in nav_paths))
    if key not in _NAV_CACHE:
        _NAV_CACHE[key] = _NavSky(nav_paths)
    return _NAV_CACHE[key].sky(gps_millis, lat_deg, lon_deg, h_m)
