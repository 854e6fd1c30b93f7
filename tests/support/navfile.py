"""A small, valid RINEX 3 GPS navigation file made up for tests (plausible orbits, not real satellites):
what the server's navigation store and the nav routes need when the shared data is absent."""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path

__all__ = ["gps_nav_text", "synthetic_table", "write_gps_nav"]

_HEADER = (
    "     3.04           N: GNSS NAV DATA    G: GPS              RINEX VERSION / TYPE\n"
    "shadowmatch tests                       20200101 000000 UTC PGM / RUN BY / DATE\n"
    "GPSA   0.1118E-07 -0.7451E-08 -0.5961E-07  0.1192E-06       IONOSPHERIC CORR\n"
    "GPSB   0.1167E+06 -0.2294E+06 -0.1311E+06  0.1049E+07       IONOSPHERIC CORR\n"
    "    18                                                      LEAP SECONDS\n"
    "                                                            END OF HEADER\n"
)


def _d(v: float) -> str:
    return f"{v: .12E}"


def gps_nav_text(toe: datetime, prns: tuple[int, ...] = tuple(range(1, 9))) -> str:
    """The text of a RINEX 3 GPS navigation file with one record per PRN, toc = toe = ``toe`` (GPS time):
    PRN k in orbital plane (k − 1) mod 6, slot (k − 1) // 6 (24 PRNs fill a GPS-like constellation)."""
    sow = ((toe.weekday() + 1) % 7) * 86400 + toe.hour * 3600 + toe.minute * 60 + toe.second
    week = (toe - datetime(1980, 1, 6, tzinfo=toe.tzinfo)).days // 7
    out = [_HEADER]
    for k, prn in enumerate(prns):
        vals = [
            [1.0e-5 * k, 1.0e-12, 0.0],  # af0, af1, af2
            [float(k), 10.0, 4.5e-9, math.tau * ((prn - 1) // 6) / 4 + 0.5 * ((prn - 1) % 6) - math.pi],
            [1.0e-6, 0.01, 5.0e-6, math.sqrt(26_560_000.0)],  # Cuc, e, Cus, √A
            [float(sow), 1.0e-7, math.tau * ((prn - 1) % 6) / 6 - math.pi, -1.0e-7],  # toe, Cic, Ω0, Cis
            [math.radians(55.0), 200.0, 0.5, -8.0e-9],  # i0, Crc, ω, Ω̇
            [1.0e-10, 1.0, float(week), 0.0],  # IDOT, codes, week, L2P
            [2.0, 0.0, -1.0e-8, float(k)],  # accuracy, health, TGD, IODC
            [float(sow) - 30.0, 4.0],  # transmission time, fit interval
        ]
        line0 = f"G{prn:02d} {toe:%Y %m %d %H %M %S}" + "".join(_d(v) for v in vals[0])
        out.append(line0 + "\n")
        for row in vals[1:]:
            out.append("    " + "".join(_d(v) for v in row) + "\n")
    return "".join(out)


def write_gps_nav(path: str | Path, toe: datetime, prns: tuple[int, ...] = tuple(range(1, 9))) -> Path:
    """Write :func:`gps_nav_text` to ``path``; returns it."""
    p = Path(path)
    p.write_text(gps_nav_text(toe, prns), encoding="ascii")
    return p


def synthetic_table(nav_text: str, t_gps_s: float, lat_deg: float, lon_deg: float, h_m: float = 5.0,
                    clock_m: float = 1234.5) -> object:
    """An :class:`~shadowmatch.core.gnss.obstable.ObsTable` of one epoch seen at (lat, lon, h) at ``t_gps_s``: a
    pseudorange to every satellite of ``nav_text`` above 10°, made with the same models SPP removes (orbit at
    transmission, satellite clock and group delay, Sagnac, Klobuchar, Saastamoinen) plus a receiver clock."""
    import numpy as np

    from shadowmatch.core.geodesy import az_el_deg, geodetic_to_ecef
    from shadowmatch.core.gnss.corrections import klobuchar_m, sagnac_m, tropo_saastamoinen_m
    from shadowmatch.core.gnss.navdata import nav_from_text
    from shadowmatch.core.gnss.obstable import ObsTable
    from shadowmatch.core.gnss.orbits import CLIGHT_MPS, sat_pos_clk

    nav = nav_from_text(nav_text)
    prn = nav.kepler["G"]["prn"].astype(np.int64)
    x = np.array(geodetic_to_ecef(lat_deg, lon_deg, h_m))
    sys = np.full(prn.size, "G")
    tau = np.full(prn.size, 0.075)
    for _ in range(4):  # transmission time by iteration
        pos, dts, _, _ = sat_pos_clk(nav, sys, prn, t_gps_s - tau)
        tau = np.linalg.norm(pos - x, axis=1) / CLIGHT_MPS
    az, el = az_el_deg(x[None, :].repeat(prn.size, 0), pos)
    keep = el > 10.0
    r = np.linalg.norm(pos - x, axis=1) + sagnac_m(pos, x)
    atm = klobuchar_m(nav.ion_gps, t_gps_s, lat_deg, lon_deg, az, el) + tropo_saastamoinen_m(lat_deg, h_m, el)
    pr = r + atm - CLIGHT_MPS * dts + CLIGHT_MPS * nav.kepler["G"]["tgd"] + clock_m
    n = int(keep.sum())
    return ObsTable(np.array([t_gps_s]), np.zeros(n, dtype=np.int64), sys[keep].astype("<U1"), prn[keep], pr[keep],
                    np.full(n, 45.0), np.full(n, "C1C", dtype="<U3"), doppler_hz=np.zeros(n))
