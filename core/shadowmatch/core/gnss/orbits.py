"""Broadcast orbits and satellite clocks, vectorised over many (satellite, time) rows.

- GPS, Galileo, BeiDou, QZSS: Keplerian elements with harmonic corrections (IS-GPS-200 Table 20-IV;
  Galileo OS SIS ICD §5.1.1; BeiDou ICD B1I §5.2.4, with the GEO satellites — PRN 1–5 and 59–63 — computed
  in an inertial frame and rotated by −5° about x and by Ωe·tk about z).
- GLONASS: the broadcast state (position, velocity, luni-solar acceleration in PZ-90) integrated with
  4th-order Runge–Kutta in 60 s steps under the J2 field and Earth rotation (GLONASS ICD 5.1 A.3.1.2).
- Clocks: af0 + af1·dt + af2·dt² with the relativistic correction −2·√(μA)·e·sinE / c² (Kepler);
  −τn + γn·dt (GLONASS).
- Ephemeris selection follows RTKLIB's: the record with the nearest toe within the system's validity
  (GPS/QZSS 2 h, Galileo 4 h with I/NAV records and toe ≤ t, BeiDou 6 h, GLONASS 30 min).

Positions are ECEF at the given (transmission) time [m]; the Earth rotation during signal travel (Sagnac)
is applied separately by :func:`shadowmatch.core.gnss.corrections.sagnac_m`.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.gnss.navdata import Nav

__all__ = [
    "CLIGHT_MPS",
    "MAX_DTOE_S",
    "broadcast_clock_poly",
    "glonass_pos_clk",
    "kepler_pos_clk",
    "sat_pos_clk",
    "select_eph",
]


CLIGHT_MPS = 299792458.0
"""Speed of light [m/s]."""
OMGE_GPS = 7.2921151467e-5
"""Earth rotation rate, WGS84 / GPS, Galileo, QZSS [rad/s]."""
OMGE_BDS = 7.292115e-5
"""Earth rotation rate, CGCS2000 [rad/s]."""
MU_GPS = 3.9860050e14
"""Gravitational constant GM, GPS/QZSS [m³/s²]."""
MU_GAL = 3.986004418e14
"""GM, Galileo and BeiDou [m³/s²]."""
MU_GLO = 3.9860044e14
J2_GLO = 1.0826257e-3
RE_GLO_M = 6378136.0
OMGE_GLO = 7.292115e-5
GLO_STEP_S = 60.0
"""RK4 integration step for GLONASS [s]."""

MAX_DTOE_S: dict[str, float] = {"G": 7200.0, "J": 7200.0, "E": 14400.0, "C": 21600.0, "R": 1800.0}
"""Largest |t − toe| for which a broadcast record is used, per system [s]."""

_COS_5 = np.cos(np.radians(-5.0))
_SIN_5 = np.sin(np.radians(-5.0))


def select_eph(nav: Nav, sys: str, prn: I64, t_gps_s: F64) -> I64:
    """Row index into ``nav.kepler[sys]`` (or ``nav.glonass`` for 'R') of the record to use for each
    (prn, t), or −1 when no record is valid. ``prn`` and ``t_gps_s``: (n,) arrays."""
    tab = nav.glonass if sys == "R" else nav.kepler.get(sys)
    out = np.full(prn.shape, -1, dtype=np.int64)
    if not tab or tab["prn"].size == 0:
        return out
    tprn = tab["prn"].astype(np.int64)
    toe = tab["toe"]
    usable = np.ones(tprn.size, dtype=bool)
    if sys == "E":
        codes = np.nan_to_num(tab["codes"]).astype(np.int64)
        inav = (codes & (1 << 9)) != 0
        if inav.any():
            usable &= inav
    maxdt = MAX_DTOE_S[sys]
    for p in np.unique(prn):
        rows = np.flatnonzero((tprn == p) & usable)
        if rows.size == 0:
            continue
        sel = prn == p
        dt = t_gps_s[sel][:, None] - toe[rows][None, :]  # (k, m)
        bad = np.abs(dt) > maxdt
        if sys == "E":
            bad |= dt < 0.0  # Galileo: toe must not be in the future (RTKLIB's AOD ≥ 0)
        score = np.where(bad, np.inf, np.abs(dt))
        # nearest toe; ties go to the later record, as RTKLIB's "<=" does
        j = score.shape[1] - 1 - np.argmin(score[:, ::-1], axis=1)
        ok = np.isfinite(score[np.arange(score.shape[0]), j])
        out[np.flatnonzero(sel)] = np.where(ok, rows[j], -1)
    return out


def kepler_pos_clk(nav: Nav, sys: str, idx: I64, t_gps_s: F64) -> tuple[F64, F64, F64]:
    """Satellite ECEF position [m] (n, 3), clock bias [s] (n,) incl. relativity, and the (n,) variance of
    the broadcast orbit/clock (from SV accuracy) [m²] for Keplerian systems. ``idx`` ≥ 0 rows of
    ``nav.kepler[sys]``."""
    e = {k: v[idx] for k, v in nav.kepler[sys].items()}
    mu = MU_GPS if sys in "GJ" else MU_GAL
    omge = OMGE_BDS if sys == "C" else OMGE_GPS
    a = e["sqrta"] ** 2
    tk = t_gps_s - e["toe"]
    n = np.sqrt(mu / a**3) + e["dn"]
    m = e["m0"] + n * tk
    ecc = e["e"]
    ea = m.copy()
    for _ in range(12):  # Newton; converges to 1e-15 in < 6 iterations for e < 0.03
        f = ea - ecc * np.sin(ea) - m
        ea = ea - f / (1.0 - ecc * np.cos(ea))
    sin_e, cos_e = np.sin(ea), np.cos(ea)
    u = np.arctan2(np.sqrt(1.0 - ecc * ecc) * sin_e, cos_e - ecc) + e["omg"]
    r = a * (1.0 - ecc * cos_e)
    inc = e["i0"] + e["idot"] * tk
    s2u, c2u = np.sin(2.0 * u), np.cos(2.0 * u)
    u = u + e["cus"] * s2u + e["cuc"] * c2u
    r = r + e["crs"] * s2u + e["crc"] * c2u
    inc = inc + e["cis"] * s2u + e["cic"] * c2u
    x, y = r * np.cos(u), r * np.sin(u)
    cosi, sini = np.cos(inc), np.sin(inc)
    toes = e["toe_sow"]
    if sys == "C":
        geo = (e["prn"] <= 5) | (e["prn"] >= 59)
    else:
        geo = np.zeros(idx.size, dtype=bool)
    pos = _orbit_plane_to_frame(x, y, cosi, sini, e["omg0"] + (e["omgd"] - omge) * tk - omge * toes)
    if geo.any():
        pg = _orbit_plane_to_frame(x[geo], y[geo], cosi[geo], sini[geo],
                                   e["omg0"][geo] + e["omgd"][geo] * tk[geo] - omge * toes[geo])
        px, py, pz = pg[:, 0], pg[:, 1], pg[:, 2]
        sino, coso = np.sin(omge * tk[geo]), np.cos(omge * tk[geo])
        pos[geo, 0] = px * coso + py * sino * _COS_5 + pz * sino * _SIN_5
        pos[geo, 1] = -px * sino + py * coso * _COS_5 + pz * coso * _SIN_5
        pos[geo, 2] = -py * _SIN_5 + pz * _COS_5
    dts = _clock_poly(e["af0"], e["af1"], e["af2"], t_gps_s - e["toc"])
    dts = dts - 2.0 * np.sqrt(mu * a) * ecc * sin_e / CLIGHT_MPS**2
    var = _ura_var(sys, e["sva"])
    return pos, dts, var


def _orbit_plane_to_frame(x: F64, y: F64, cos_i: F64, sin_i: F64, omega_rad: F64) -> F64:
    """(n, 3) position from orbital-plane coordinates (x, y) [m], inclination and node longitude ``omega_rad``."""
    so, co = np.sin(omega_rad), np.cos(omega_rad)
    return np.stack([x * co - y * cos_i * so, x * so + y * cos_i * co, y * sin_i], axis=1)


def _clock_poly(af0: F64, af1: F64, af2: F64, dt_s: F64) -> F64:
    """Broadcast clock polynomial af0 + af1·dt + af2·dt² [s] at ``dt_s`` [s] from toc."""
    return af0 + af1 * dt_s + af2 * dt_s * dt_s


def _glonass_clock(nav: Nav, idx: I64, t_gps_s: F64) -> F64:
    """GLONASS clock bias −τn + γn·(t − toe) [s] (RINEX stores −τn)."""
    g = nav.glonass
    return g["taun"][idx] + g["gamn"][idx] * (t_gps_s - g["toe"][idx])


def _ura_var(sys: str, sva: F64) -> F64:
    """Orbit + clock error variance [m²] from the broadcast accuracy field (metres in RINEX; Galileo SISA)."""
    v = np.where(np.isfinite(sva) & (sva > 0) & (sva < 6000.0), sva, 6000.0)
    return v * v


def _glo_deriv(x: F64, acc: F64) -> F64:
    r2 = np.einsum("ij,ij->i", x[:, :3], x[:, :3])
    r3 = r2 * np.sqrt(r2)
    a = 1.5 * J2_GLO * MU_GLO * RE_GLO_M**2 / r2 / r3
    b = 5.0 * x[:, 2] ** 2 / r2
    c = -MU_GLO / r3 - a * (1.0 - b)
    w2 = OMGE_GLO**2
    d = np.empty_like(x)
    d[:, :3] = x[:, 3:]
    d[:, 3] = (c + w2) * x[:, 0] + 2.0 * OMGE_GLO * x[:, 4] + acc[:, 0]
    d[:, 4] = (c + w2) * x[:, 1] - 2.0 * OMGE_GLO * x[:, 3] + acc[:, 1]
    d[:, 5] = (c - 2.0 * a) * x[:, 2] + acc[:, 2]
    return d


def glonass_pos_clk(nav: Nav, idx: I64, t_gps_s: F64) -> tuple[F64, F64, F64]:
    """GLONASS ECEF position [m] (n, 3), clock bias [s] (n,) and variance [m²] (n,) by RK4 integration."""
    g = nav.glonass
    dt = t_gps_s - g["toe"][idx]
    dts = _glonass_clock(nav, idx, t_gps_s)
    x = np.concatenate([g["pos_m"][idx], g["vel_mps"][idx]], axis=1)
    acc = g["acc_mps2"][idx]
    rem = dt.copy()
    while np.any(np.abs(rem) > 1e-9):
        h = np.clip(rem, -GLO_STEP_S, GLO_STEP_S)
        hh = h[:, None]
        k1 = _glo_deriv(x, acc)
        k2 = _glo_deriv(x + k1 * hh / 2.0, acc)
        k3 = _glo_deriv(x + k2 * hh / 2.0, acc)
        k4 = _glo_deriv(x + k3 * hh, acc)
        x = x + (k1 + 2.0 * k2 + 2.0 * k3 + k4) * hh / 6.0
        rem = rem - h
    var = np.full(idx.size, 5.0**2)  # RTKLIB's ERREPH_GLO
    return x[:, :3], dts, var


def broadcast_clock_poly(nav: Nav, sys: str, idx: I64, t_gps_s: F64) -> F64:
    """Satellite clock bias without the relativistic term [s] (n,), as used to correct the transmission
    time (RTKLIB's ``ephclk``)."""
    if sys == "R":
        return _glonass_clock(nav, idx, t_gps_s)
    e = nav.kepler[sys]
    af0, af1, af2, dt0 = e["af0"][idx], e["af1"][idx], e["af2"][idx], t_gps_s - e["toc"][idx]
    dt = dt0
    for _ in range(2):
        dt = dt0 - _clock_poly(af0, af1, af2, dt)
    return _clock_poly(af0, af1, af2, dt)


SAT_RADIUS_M = (1.0e7, 1.0e8)
"""Distances [m] from the Earth's centre a computed satellite position must lie between."""
MAX_SAT_SPEED_MPS = 1.0e4
"""Fastest plausible satellite velocity [m/s] (ECEF; GNSS orbits: about 4 km/s)."""


def sat_pos_clk(nav: Nav, sys: NDArray[np.str_], prn: I64, t_gps_s: F64,
                eph_idx: dict[str, I64] | None = None) -> tuple[F64, F64, F64, NDArray[np.bool_]]:
    """Positions [m] (n, 3), clocks [s] (n,), variances [m²] (n,) and a validity mask (n,) for mixed rows.

    ``sys`` (n,) RINEX letters, ``prn`` (n,), ``t_gps_s`` (n,) times [GPS s] (transmission times).
    Rows without a valid or healthy record get NaN and ``False``. ``eph_idx``: precomputed
    :func:`select_eph` rows per system (same row order as the mask ``sys == s``).
    """
    n = prn.size
    pos = np.full((n, 3), np.nan)
    dts = np.full(n, np.nan)
    var = np.full(n, np.nan)
    for s in np.unique(sys):
        s = str(s)
        if s not in MAX_DTOE_S:
            continue
        rows = np.flatnonzero(sys == s)
        idx = eph_idx[s] if eph_idx is not None and s in eph_idx else select_eph(nav, s, prn[rows], t_gps_s[rows])
        ok = idx >= 0
        if s == "R":
            if ok.any():
                healthy = np.nan_to_num(nav.glonass["health"][idx[ok]]) == 0
                rr = rows[ok][healthy]
                p, c, v = glonass_pos_clk(nav, idx[ok][healthy], t_gps_s[rr])
                pos[rr], dts[rr], var[rr] = p, c, v
        elif ok.any():
            svh = np.nan_to_num(nav.kepler[s]["svh"][idx[ok]])
            healthy = svh == 0
            if s == "E":  # Galileo: only the E1-B data validity and signal health bits (0–2) matter for E1
                healthy = (svh.astype(np.int64) & 0b111) == 0
            rr = rows[ok][healthy]
            p, c, v = kepler_pos_clk(nav, s, idx[ok][healthy], t_gps_s[rr])
            pos[rr], dts[rr], var[rr] = p, c, v
    valid = np.isfinite(dts) & np.all(np.isfinite(pos), axis=1)
    # a corrupt record (a flipped digit in √a or Δn) can still compute: positions off any GNSS orbit
    # (10,000–100,000 km from the Earth's centre) and clocks off by a second are not satellites
    with np.errstate(invalid="ignore", over="ignore"):
        r_m = np.sqrt(np.einsum("ij,ij->i", pos, pos))
        valid &= (r_m > SAT_RADIUS_M[0]) & (r_m < SAT_RADIUS_M[1]) & (np.abs(dts) < 1.0)
    pos[~valid] = np.nan
    dts[~valid] = np.nan
    return pos, dts, var, valid
