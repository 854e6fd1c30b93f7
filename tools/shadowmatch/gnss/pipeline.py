"""RINEX observation + navigation files → :class:`Epoch` objects with azimuth, elevation and an SPP fix.

Each epoch lists every satellite with a valid broadcast ephemeris above ``min_el_deg`` at the receiver:
*tracked* (with its C/N0 and pseudorange) when the observation file has it, *not tracked* otherwise (the
information shadow matching needs most). Azimuth and elevation are computed from the SPP fix of that
epoch (else the last good fix, else the header's approximate position); the fix becomes the epoch's
:class:`InitialFix` (``source='spp'``, with its east/north covariance).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.geodesy import az_el_deg
from shadowmatch.core.observations import (
    Constellation,
    Epoch,
    InitialFix,
    ReadStats,
    SatelliteObs,
    gps_millis_to_utc,
)
from shadowmatch.gnss.measurements import RowMeasurements, doppler_velocity, row_measurements
from shadowmatch.gnss.orbits import OMGE_GPS, sat_pos_clk
from shadowmatch.gnss.rinex import Nav, ObsTable, read_nav, read_obs
from shadowmatch.gnss.spp import SppOptions, SppSolution, prepare_rows, spp

__all__ = ["rinex_epochs", "visible_satellites"]

log = logging.getLogger(__name__)

_SIGNAL = {"C1C": "1C", "C1W": "1W", "C1P": "1P", "C1X": "1X", "C1L": "1L", "C1S": "1S", "C1B": "1B",
           "C2I": "2I", "C1I": "2I", "C2X": "2X", "C2Q": "2Q", "C1": "1C", "P1": "1P", "C2": "2I", "C5A": "5A"}
_TRAVEL_S = 0.075
"""Typical signal travel time used to place untracked satellites [s]."""


def _catalogue(nav: Nav, systems: str) -> tuple[NDArray[np.str_], NDArray[np.int64]]:
    """(sys, prn) of every satellite with at least one broadcast record."""
    sys_l: list[str] = []
    prn_l: list[int] = []
    for s in systems:
        tab = nav.glonass if s == "R" else nav.kepler.get(s)
        if not tab or tab["prn"].size == 0:
            continue
        for p in np.unique(tab["prn"]).astype(np.int64):
            sys_l.append(s)
            prn_l.append(int(p))
    return np.array(sys_l, dtype="<U1"), np.array(prn_l, dtype=np.int64)


def visible_satellites(nav: Nav, t_gps_s: float, rx_ecef_m: F64, min_el_deg: float = 0.0,
                       systems: str = "GRECJ") -> tuple[NDArray[np.str_], NDArray[np.int64], F64, F64]:
    """(sys, prn, az_deg, el_deg) of every satellite with a valid, healthy ephemeris above ``min_el_deg``
    seen from ``rx_ecef_m`` (3,) [m] at ``t_gps_s`` [GPS s]."""
    sys, prn = _catalogue(nav, systems)
    if sys.size == 0:
        return sys, prn, np.zeros(0), np.zeros(0)
    pos, _, _, ok = sat_pos_clk(nav, sys, prn, np.full(prn.size, t_gps_s - _TRAVEL_S))
    pos = _sagnac(np.where(ok[:, None], pos, 0.0), _TRAVEL_S)
    az, el = az_el_deg(rx_ecef_m, np.where(ok[:, None], pos, rx_ecef_m + 1.0))
    keep = ok & (el >= min_el_deg)
    return sys[keep], prn[keep], az[keep], el[keep]


def _nav_span(nav: Nav) -> tuple[str, str]:
    toes = [t["toe"] for t in [*nav.kepler.values(), nav.glonass] if t and t["toe"].size]
    if not toes:
        return "nothing", "nothing"
    allt = np.concatenate(toes)
    f = "%Y-%m-%d %H:%M"
    return (f"{gps_millis_to_utc(float(allt.min()) * 1000.0):{f}}", f"{gps_millis_to_utc(float(allt.max()) * 1000.0):{f}}")


def _sagnac(pos: F64, tau_s: F64 | float) -> F64:
    """Rotate satellite positions at transmission time into the ECEF frame at reception time."""
    a = OMGE_GPS * np.asarray(tau_s)
    c, s = np.cos(a), np.sin(a)
    out = pos.copy()
    out[:, 0] = c * pos[:, 0] + s * pos[:, 1]
    out[:, 1] = -s * pos[:, 0] + c * pos[:, 1]
    return out


def _ranging_fields(meas: RowMeasurements, j: int) -> dict[str, object]:
    """The ranging fields of row ``j`` for :class:`SatelliteObs` (absent when not all known)."""
    out: dict[str, object] = {}
    pos = meas.sat_ecef_m[j]
    prc = float(meas.pr_corrected_m[j])
    if math.isfinite(prc) and np.all(np.isfinite(pos)):
        out["pr_corrected_m"] = prc
        out["sat_ecef_m"] = (float(pos[0]), float(pos[1]), float(pos[2]))
    vel = meas.sat_vel_ecef_mps[j]
    rate = float(meas.range_rate_mps[j])
    if math.isfinite(rate) and abs(rate) < 1.0e4 and np.all(np.isfinite(vel)):
        out["range_rate_mps"] = rate
        out["sat_vel_ecef_mps"] = (float(vel[0]), float(vel[1]), float(vel[2]))
    return out


def rinex_epochs(
    obs_path: str | Path,
    nav_paths: Sequence[str | Path],
    *,
    stats: ReadStats | None = None,
    opts: SppOptions = SppOptions(),
    min_el_deg: float = 0.0,
    include_untracked: bool = True,
    solutions: list[SppSolution] | None = None,
) -> list[Epoch]:
    """Epochs from a RINEX observation file and its navigation files (see module docstring).

    ``solutions``: if a list is given, the per-epoch :class:`SppSolution` objects are appended to it.
    """
    st = stats if stats is not None else ReadStats()
    obs = read_obs(obs_path)
    nav = read_nav(list(nav_paths))
    return epochs_from_tables(obs, nav, st, opts=opts, min_el_deg=min_el_deg,
                              include_untracked=include_untracked, solutions=solutions)


def epochs_from_tables(
    obs: ObsTable,
    nav: Nav,
    stats: ReadStats,
    *,
    opts: SppOptions = SppOptions(),
    min_el_deg: float = 0.0,
    include_untracked: bool = True,
    solutions: list[SppSolution] | None = None,
) -> list[Epoch]:
    """:func:`rinex_epochs` on tables already read."""
    stats.lines += obs.prn.size
    stats.records += obs.prn.size
    for reason, n in (obs.skipped or ({"bad_record": obs.n_skipped} if obs.n_skipped else {})).items():
        stats.skip(reason, n)
    found = set(np.unique(obs.sys).tolist())
    present = found & set("GRECJ")
    if not present:
        raise ObservationError(
            f"{obs.source}: no GPS, GLONASS, Galileo, BeiDou or QZSS observation in the observation file "
            f"(systems found: {''.join(sorted(found)) or 'none'}): nothing to position with"
        )
    if not present & nav.systems():
        raise ObservationError(
            f"{obs.source}: the navigation files ({', '.join(nav.sources)}) have no ephemeris for the observed "
            f"systems {''.join(sorted(present))} (navigation has {''.join(sorted(nav.systems())) or 'none'})"
        )
    rows = prepare_rows(obs, nav, opts.systems)
    if not rows.valid.any():
        tmin, tmax = _nav_span(nav)
        raise ObservationError(
            f"{obs.source}: no satellite has a valid broadcast ephemeris at the observation times "
            f"({gps_millis_to_utc(obs.t_gps_s[0] * 1000.0):%Y-%m-%d %H:%M} to "
            f"{gps_millis_to_utc(obs.t_gps_s[-1] * 1000.0):%Y-%m-%d %H:%M} UTC); the navigation files "
            f"({', '.join(nav.sources)}) cover {tmin} to {tmax}: use navigation data of the same day"
        )
    sols = spp(obs, nav, opts, rows=rows)
    if solutions is not None:
        solutions.extend(sols)
    src = f"rinex:{obs.source}"[:64]
    # Receiver position per epoch: its fix, else the last good fix, else the header's approximate position.
    last: F64 | None = obs.approx_ecef_m
    rx_all = np.full((obs.n_epochs, 3), np.nan)
    for k, sol in enumerate(sols):
        if sol.ok:
            last = sol.ecef_m
        if last is not None:
            rx_all[k] = last
    if obs.approx_ecef_m is None:  # back-fill epochs before the first fix
        good = np.flatnonzero(np.isfinite(rx_all[:, 0]))
        if good.size:
            rx_all[: good[0]] = rx_all[good[0]]
    meas = row_measurements(obs, nav, rows, rx_all)
    # Every satellite with an ephemeris, at every epoch, in one vectorised call.
    cat_sys, cat_prn = _catalogue(nav, opts.systems)
    ns = cat_sys.size
    have = np.isfinite(rx_all[:, 0])
    ek = np.repeat(np.flatnonzero(have), ns)
    rs = np.tile(cat_sys, int(have.sum()))
    rp = np.tile(cat_prn, int(have.sum()))
    pos, _, _, ok = sat_pos_clk(nav, rs, rp, obs.t_gps_s[ek] - _TRAVEL_S)
    pos = _sagnac(np.where(ok[:, None], pos, 0.0), _TRAVEL_S)
    rxr = rx_all[ek]
    az, el = az_el_deg(rxr, np.where(ok[:, None], pos, rxr + np.array([0.0, 0.0, 1.0])))
    el = np.where(ok, el, -90.0)
    out: list[Epoch] = []
    n_nopos = int((~have).sum())
    vis_start = np.searchsorted(ek, np.arange(obs.n_epochs + 1))
    lo_el = min(min_el_deg, -5.0)
    for k, sl in enumerate(obs.epoch_slices()):
        if not have[k]:
            continue
        t = float(obs.t_gps_s[k])
        sol = sols[k]
        a, b = int(vis_start[k]), int(vis_start[k + 1])
        vis = {(str(rs[i]), int(rp[i])): (float(az[i]), float(el[i])) for i in range(a, b) if el[i] >= lo_el}
        sats: list[SatelliteObs] = []
        seen: set[tuple[str, int]] = set()
        for j in range(sl.start, sl.stop):
            key = (str(obs.sys[j]), int(obs.prn[j]))
            if key not in vis or key[0] not in opts.systems:
                continue
            s_az, s_el = vis[key]
            if s_el < min_el_deg:
                continue
            cn0 = float(obs.cn0_dbhz[j])
            pr = float(obs.pr_m[j])
            seen.add(key)
            sats.append(SatelliteObs(
                constellation=Constellation(key[0]), prn=key[1], signal=_SIGNAL.get(str(obs.code[j])),
                az_deg=s_az, el_deg=s_el, cn0_dbhz=min(cn0, 70.0) if math.isfinite(cn0) and cn0 > 0 else None,
                tracked=True, pseudorange_m=pr if math.isfinite(pr) and 0 < pr < 1e8 else None,
                **_ranging_fields(meas, j),
            ))
        if include_untracked:
            for (s, p), (s_az, s_el) in vis.items():
                if (s, p) not in seen and s_el >= max(min_el_deg, 0.0):
                    sats.append(SatelliteObs(constellation=Constellation(s), prn=p, az_deg=s_az, el_deg=s_el,
                                             tracked=False))
        fix = None
        if sol.ok:
            cen = sol.cov_en_m2
            cov = [[float(cen[0, 0]), float(cen[0, 1])], [float(cen[1, 0]), float(cen[1, 1])]]
            try:
                fix = InitialFix(lat_deg=sol.lat_deg, lon_deg=sol.lon_deg, h_m=float(np.clip(sol.h_m, -1000, 20000)),
                                 accuracy_m=float(min(math.sqrt(0.5 * (cen[0, 0] + cen[1, 1])), 10000.0)),
                                 cov_en_m2=cov, source="spp")
            except ValueError:
                fix = None
        vel = doppler_velocity(meas.sat_ecef_m[sl], meas.sat_vel_ecef_mps[sl], meas.range_rate_mps[sl],
                               meas.el_deg[sl], obs.cn0_dbhz[sl], rx_all[k])
        v_enu, v_sig = (None, None)
        if vel is not None and math.hypot(*vel[0]) < 200.0:
            v_enu, v_sig = (float(vel[0][0]), float(vel[0][1]), float(vel[0][2])), min(100.0, vel[1])
        out.append(Epoch(utc=gps_millis_to_utc(t * 1000.0), gps_millis=t * 1000.0, satellites=sats, fix=fix,
                         velocity_enu_mps=v_enu, velocity_sigma_mps=v_sig, source=src))
    if n_nopos:
        stats.skip("epoch_without_position", n_nopos)
    stats.epochs += len(out)
    return out
