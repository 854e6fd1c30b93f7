"""Independent reference computations with RTKLIB through ``pyrtklib`` (a development dependency).

Used by the tests and ``benchmarks/spp.py`` only: satellite positions and clocks at transmission time
(RTKLIB ``satposs``) and RTKLIB's single point positioning (``pntpos``) on the same files.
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

__all__ = ["RtklibData", "load", "rtklib_sat_positions", "rtklib_spp"]

_GPST0_UNIX = 315964800.0  # 1980-01-06 in Unix seconds


@dataclass
class RtklibData:
    obs: Any
    nav: Any
    epochs: list[tuple[int, int]]  # (first row, count) per epoch


def load(obs_path: str | Path, nav_paths: Sequence[str | Path]) -> RtklibData:
    """Read the files with RTKLIB's own RINEX reader."""
    import pyrtklib as rk

    obs, nav, sta = rk.obs_t(), rk.nav_t(), rk.sta_t()
    rk.readrnx(str(obs_path), 1, "", obs, nav, sta)
    for p in nav_paths:
        rk.readrnx(str(p), 1, "", obs, nav, sta)
    rk.sortobs(obs)
    rk.uniqnav(nav)
    epochs = []
    i = 0
    while i < obs.n:
        m = 0
        while i + m < obs.n and rk.timediff(obs.data[i + m].time, obs.data[i].time) < 0.05:
            m += 1
        epochs.append((i, m))
        i += m
    return RtklibData(obs, nav, epochs)


def _sat_id(rk: Any, sat: int) -> str:
    prn = rk.Arr1Dint(1)
    sys = rk.satsys(sat, prn)
    letter = {rk.SYS_GPS: "G", rk.SYS_GLO: "R", rk.SYS_GAL: "E", rk.SYS_QZS: "J", rk.SYS_CMP: "C"}.get(sys, "X")
    p = prn[0] - 192 if letter == "J" else prn[0]
    return f"{letter}{p:02d}"


def _t_gps(t: Any) -> float:
    return float(t.time) + float(t.sec) - _GPST0_UNIX


def rtklib_sat_positions(data: RtklibData, epoch_indices: Sequence[int]) -> dict[tuple[int, str], F64]:
    """{(epoch index, 'G05'): [x, y, z, dts]} at transmission time (ECEF, no Sagnac) for the epochs asked."""
    import pyrtklib as rk

    out: dict[tuple[int, str], F64] = {}
    for k in epoch_indices:
        i, m = data.epochs[k]
        svh = rk.Arr1Dint(m)
        rs, dts, var = rk.Arr1Ddouble(6 * m), rk.Arr1Ddouble(2 * m), rk.Arr1Ddouble(m)
        rk.satposs(data.obs.data[i].time, data.obs.data[i : i + m].ptr, m, data.nav, 0, rs, dts, var, svh)
        for j in range(m):
            if rs[6 * j] == 0.0 or svh[j] != 0:
                continue
            out[(k, _sat_id(rk, data.obs.data[i + j].sat))] = np.array(
                [rs[6 * j], rs[6 * j + 1], rs[6 * j + 2], dts[2 * j]]
            )
    return out


def rtklib_spp(
    data: RtklibData, el_mask_deg: float = 15.0, raim: bool = False
) -> tuple[F64, F64, NDArray[np.bool_], NDArray[np.bool_]]:
    """RTKLIB ``pntpos`` for every epoch: (t_gps_s (n,), ecef_m (n, 3), validated (n,), computed (n,)).

    ``validated``: RTKLIB accepted the fix (its χ² and GDOP checks passed, stat ≠ 0). ``computed``: the
    least squares converged (``ecef_m`` is filled) even if the checks then rejected it."""
    import pyrtklib as rk

    opt = rk.prcopt_default
    opt.mode = rk.PMODE_SINGLE
    opt.navsys = rk.SYS_GPS | rk.SYS_GLO | rk.SYS_GAL | rk.SYS_CMP | rk.SYS_QZS
    opt.elmin = math.radians(el_mask_deg)
    opt.tropopt = rk.TROPOPT_SAAS
    opt.ionoopt = rk.IONOOPT_BRDC
    opt.sateph = rk.EPHOPT_BRDC
    opt.posopt[4] = 1 if raim else 0
    n = len(data.epochs)
    t = np.zeros(n)
    xyz = np.full((n, 3), np.nan)
    ok = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    for k, (i, m) in enumerate(data.epochs):
        sol = rk.sol_t()
        ssat = rk.Arr1Dssat_t(rk.MAXSAT)
        msg = rk.Arr1Dchar(100)
        azel = rk.Arr1Ddouble(2 * m)
        r = rk.pntpos(data.obs.data[i : i + m].ptr, m, data.nav, opt, sol, azel, ssat.ptr, msg)
        t[k] = _t_gps(data.obs.data[i].time)
        if sol.rr[0] != 0.0:
            xyz[k] = [sol.rr[0], sol.rr[1], sol.rr[2]]
            done[k] = True
            ok[k] = bool(r) and sol.stat != 0
    return t, xyz, ok, done
