"""Observation tables + navigation data → :class:`Epoch` objects with azimuth, elevation, ranging fields and
an SPP fix: the one epoch builder of RINEX observation files (:mod:`shadowmatch.core.obs.readers.rinex`) and of Android
raw measurements (:mod:`shadowmatch.core.obs.rawgnss`).

Each epoch lists every satellite with a valid broadcast ephemeris above ``min_el_deg`` at the receiver:
*tracked* (with its C/N0 and pseudorange, one entry per signal: L1 and L5 of a satellite are two) when the
table has it, *not tracked* otherwise (the information shadow matching needs most). Azimuth and elevation
are computed from the SPP fix of that epoch (else the last good fix, else the table's approximate
position); the fix becomes the epoch's :class:`InitialFix` (``source='spp'``, with its east/north
covariance). Signals of the L5 band (GPS/QZSS L5, Galileo E5a, BeiDou B2a) get a receiver clock of their own
in SPP (phones' inter-frequency bias is metres); their ``pr_corrected_m`` is then moved onto the clock of
the same constellation's L1-band signals by the difference of the two clocks SPP estimated, so that a
matcher with one clock per constellation can use both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.geodesy import az_el_deg, geodetic_to_ecef
from shadowmatch.core.gnss.gnssrows import RowMeasurements, doppler_velocity, row_measurements
from shadowmatch.core.gnss.navdata import Nav
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import OMGE_GPS, sat_pos_clk
from shadowmatch.core.gnss.spp import N_BAND_GROUPS, SppOptions, SppSolution, prepare_rows, spp
from shadowmatch.core.obs.observations import (
    Constellation,
    Epoch,
    InitialFix,
    ReadStats,
    SatelliteObs,
    gps_millis_to_utc,
)

__all__ = ["epochs_from_tables", "signal_of_code"]

_SIGNAL_V2 = {"C1C": "1C", "C1W": "1W", "C1P": "1P", "C1X": "1X", "C1L": "1L", "C1S": "1S", "C1B": "1B",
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


def _sagnac(pos: F64, tau_s: F64 | float) -> F64:
    """Rotate satellite positions at transmission time into the ECEF frame at reception time."""
    a = OMGE_GPS * np.asarray(tau_s)
    c, s = np.cos(a), np.sin(a)
    out = pos.copy()
    out[:, 0] = c * pos[:, 0] + s * pos[:, 1]
    out[:, 1] = -s * pos[:, 0] + c * pos[:, 1]
    return out


def _band_clock_shift(sol: SppSolution, group: NDArray[np.int64]) -> F64:
    """Per row of an epoch (its SPP clock ``group``), what moves an L5-band row onto its constellation's
    L1-band clock [m]: the difference of the two clocks SPP estimated (0 where either is missing)."""
    out = np.zeros(group.size)
    clk = sol.clock_m
    for g in np.unique(group):
        if N_BAND_GROUPS <= g < 2 * N_BAND_GROUPS and g < clk.size:
            d = clk[g] - clk[g - N_BAND_GROUPS]
            if math.isfinite(d):
                out[group == g] = d
    return out


def _ranging_fields(meas: RowMeasurements, j: int, clock_shift_m: float = 0.0) -> dict[str, Any]:
    """The ranging fields of row ``j`` for :class:`SatelliteObs` (absent when not all known);
    ``clock_shift_m`` is subtracted from the corrected pseudorange (:func:`_band_clock_shift`)."""
    out: dict[str, Any] = {}
    pos = meas.sat_ecef_m[j]
    prc = float(meas.pr_corrected_m[j]) - clock_shift_m
    if math.isfinite(prc) and np.all(np.isfinite(pos)):
        out["pr_corrected_m"] = prc
        out["sat_ecef_m"] = (float(pos[0]), float(pos[1]), float(pos[2]))
    vel = meas.sat_vel_ecef_mps[j]
    rate = float(meas.range_rate_mps[j])
    if math.isfinite(rate) and abs(rate) < 1.0e4 and np.all(np.isfinite(vel)):
        out["range_rate_mps"] = rate
        out["sat_vel_ecef_mps"] = (float(vel[0]), float(vel[1]), float(vel[2]))
    return out



def signal_of_code(code: str) -> str | None:
    """The signal name of a RINEX observation code as :class:`SatelliteObs` carries it: the code without its
    observable letter (``'C1C'`` → ``'1C'``, ``'C5Q'`` → ``'5Q'``; RINEX 2 ``'C1'`` → ``'1C'``)."""
    if code in _SIGNAL_V2:
        return _SIGNAL_V2[code]
    return code[1:] if len(code) == 3 and code[0] == "C" else None


def epochs_from_tables(
    obs: ObsTable,
    nav: Nav,
    stats: ReadStats,
    *,
    opts: SppOptions = SppOptions(),
    min_el_deg: float = 0.0,
    include_untracked: bool = True,
    solutions: list[SppSolution] | None = None,
    source: str = "rinex",
    fallback_fixes: Sequence[InitialFix | None] | None = None,
    keep_empty: bool = False,
) -> list[Epoch]:
    """Epochs from an observation table and navigation data (see the module docstring).

    ``stats`` receives the counts; ``opts`` the SPP settings; ``min_el_deg`` the lowest elevation listed;
    ``include_untracked`` lists the satellites with an ephemeris that the table does not have as not
    tracked; ``solutions``: if a list is given, the per-epoch :class:`SppSolution` objects are appended to
    it. ``source``: the reader's name in ``Epoch.source`` (``'rinex'``, ``'android'``). ``fallback_fixes``
    (one per epoch, or None): a fix to use where SPP has none (a phone's own fix), both as the position the
    azimuths are computed from and as the epoch's initial fix. ``keep_empty``: epochs without any position
    are kept, without satellites or fix (so that every epoch of a request gets an answer), instead of being
    dropped and counted as ``epoch_without_position``.
    """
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
        raise ObservationError(
            f"{obs.source}: no satellite has a valid broadcast ephemeris at the observation times "
            f"({gps_millis_to_utc(obs.t_gps_s[0] * 1000.0):%Y-%m-%d %H:%M} to "
            f"{gps_millis_to_utc(obs.t_gps_s[-1] * 1000.0):%Y-%m-%d %H:%M} UTC); the navigation data "
            f"({', '.join(nav.sources)}) holds {nav.span_text()}: use navigation data of the same day"
        )
    sols = spp(obs, nav, opts, rows=rows)
    if solutions is not None:
        solutions.extend(sols)
    src = f"{source}:{obs.source}"[:64]
    fb = list(fallback_fixes) if fallback_fixes is not None else [None] * obs.n_epochs
    if len(fb) != obs.n_epochs:
        raise ValueError(f"fallback_fixes: {len(fb)} for {obs.n_epochs} epochs")
    # Receiver position per epoch: its fix, else its fallback fix, else the last good fix, else the table's
    # approximate position.
    last: F64 | None = obs.approx_ecef_m
    rx_all = np.full((obs.n_epochs, 3), np.nan)
    for k, sol in enumerate(sols):
        f = fb[k]
        if sol.ok:
            last = sol.ecef_m
        elif f is not None:
            rx_all[k] = np.array(geodetic_to_ecef(f.lat_deg, f.lon_deg, f.h_m if f.h_m is not None else 0.0))
            continue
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
        t = float(obs.t_gps_s[k])
        if not have[k]:
            if keep_empty:
                out.append(Epoch(utc=gps_millis_to_utc(t * 1000.0), gps_millis=t * 1000.0, fix=fb[k], source=src))
            continue
        sol = sols[k]
        a, b = int(vis_start[k]), int(vis_start[k + 1])
        vis = {(str(rs[i]), int(rp[i])): (float(az[i]), float(el[i])) for i in range(a, b) if el[i] >= lo_el}
        sats: list[SatelliteObs] = []
        seen: set[tuple[str, int]] = set()
        ifb = _band_clock_shift(sol, rows.group[sl]) if sol.ok else np.zeros(sl.stop - sl.start)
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
                constellation=Constellation(key[0]), prn=key[1], signal=signal_of_code(str(obs.code[j])),
                az_deg=s_az, el_deg=s_el, cn0_dbhz=min(cn0, 70.0) if math.isfinite(cn0) and cn0 > 0 else None,
                tracked=True, pseudorange_m=pr if math.isfinite(pr) and 0 < pr < 1e8 else None,
                **_ranging_fields(meas, j, float(ifb[j - sl.start])),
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
        if fix is None:
            fix = fb[k]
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
