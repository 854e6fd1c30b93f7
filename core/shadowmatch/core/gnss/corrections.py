"""Propagation corrections, vectorised over satellites: Sagnac, Klobuchar ionosphere, Saastamoinen troposphere.

All take and return SI units; angles in radians only inside (``*_rad``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64
from shadowmatch.core.gnss.orbits import CLIGHT_MPS, OMGE_GPS

__all__ = [
    "FREQ_L1_HZ",
    "FREQ_L5_HZ",
    "carrier_hz",
    "klobuchar_m",
    "sagnac_m",
    "tropo_saastamoinen_m",
]


FREQ_L1_HZ = 1575.42e6
"""GPS L1 / Galileo E1 / QZSS L1 carrier [Hz]."""
FREQ_B1I_HZ = 1561.098e6
"""BeiDou B1I carrier [Hz]."""
FREQ_L5_HZ = 1176.45e6
"""GPS/QZSS L5, Galileo E5a, BeiDou B2a carrier [Hz]."""
FREQ_G1_HZ = 1602.0e6
FREQ_G1_STEP_HZ = 0.5625e6


def carrier_hz(sys: NDArray[np.str_], code: NDArray[np.str_], glo_freq_num: F64 | None = None) -> F64:
    """Carrier frequency [Hz] of each row's signal from its RINEX code (L1-band codes, BeiDou B1I/B1C,
    GLONASS G1 FDMA, and the L5 band: GPS/QZSS L5, Galileo E5a, BeiDou B2a)."""
    f = np.full(sys.shape, FREQ_L1_HZ)
    bds = sys == "C"
    codes = code.astype(str)
    f[bds & (np.char.find(codes, "2") == 1)] = FREQ_B1I_HZ
    f[np.char.find(codes, "5") == 1] = FREQ_L5_HZ
    glo = sys == "R"
    if glo.any():
        k = np.zeros(int(glo.sum())) if glo_freq_num is None else np.nan_to_num(glo_freq_num[glo])
        f[glo] = FREQ_G1_HZ + k * FREQ_G1_STEP_HZ
    return f


def sagnac_m(sat_ecef_m: F64, rx_ecef_m: F64) -> F64:
    """Range correction for Earth rotation during signal travel [m] (n,): ωe(xs·yr − ys·xr)/c · c."""
    return np.asarray(OMGE_GPS * (sat_ecef_m[:, 0] * rx_ecef_m[1] - sat_ecef_m[:, 1] * rx_ecef_m[0]) / CLIGHT_MPS)


def klobuchar_m(ion: F64 | None, t_gps_s: float, lat_deg: float, lon_deg: float, az_deg: F64, el_deg: F64) -> F64:
    """GPS broadcast (Klobuchar) ionospheric delay on L1 [m] (n,) (IS-GPS-200 §20.3.3.5.2.5).

    ``ion``: α0..α3, β0..β3; None or all zeros uses RTKLIB's default parameters.
    """
    if ion is None or not np.any(ion):
        ion = np.array([0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06,
                        0.1167e06, -0.2294e06, -0.1311e06, 0.1049e07])
    az_rad = np.radians(az_deg)
    el_sc = np.radians(el_deg) / np.pi  # semicircles
    phi_u = lat_deg / 180.0
    lam_u = lon_deg / 180.0
    psi = 0.0137 / (el_sc + 0.11) - 0.022
    phi_i = np.clip(phi_u + psi * np.cos(az_rad), -0.416, 0.416)
    lam_i = lam_u + psi * np.sin(az_rad) / np.cos(phi_i * np.pi)
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * np.pi)
    t = np.mod(43200.0 * lam_i + t_gps_s, 86400.0)
    f = 1.0 + 16.0 * (0.53 - el_sc) ** 3
    amp = ion[0] + phi_m * (ion[1] + phi_m * (ion[2] + phi_m * ion[3]))
    per = ion[4] + phi_m * (ion[5] + phi_m * (ion[6] + phi_m * ion[7]))
    amp = np.maximum(amp, 0.0)
    per = np.maximum(per, 72000.0)
    x = 2.0 * np.pi * (t - 50400.0) / per
    delay_s = f * np.where(np.abs(x) < 1.57, 5e-9 + amp * (1.0 + x * x * (-0.5 + x * x / 24.0)), 5e-9)
    return np.asarray(CLIGHT_MPS * delay_s, dtype=np.float64)


def tropo_saastamoinen_m(lat_deg: float, h_m: float, el_deg: F64, humidity: float = 0.7) -> F64:
    """Slant tropospheric delay [m] (n,): Saastamoinen with a standard atmosphere, 1/sin(el) mapping
    (the model RTKLIB's SPP uses)."""
    if h_m < -100.0 or h_m > 1.0e4:
        return np.zeros_like(el_deg)
    hgt = max(h_m, 0.0)
    pres = 1013.25 * (1.0 - 2.2557e-5 * hgt) ** 5.2568
    temp = 15.0 - 6.5e-3 * hgt + 273.16
    e = 6.108 * humidity * np.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    sin_el = np.sin(np.radians(np.maximum(el_deg, 1.0)))
    lat_rad = np.radians(lat_deg)
    trph = 0.0022768 * pres / (1.0 - 0.00266 * np.cos(2.0 * lat_rad) - 0.00028 * hgt / 1e3) / sin_el
    trpw = 0.002277 * (1255.0 / temp + 0.05) * e / sin_el
    return np.asarray(np.where(el_deg > 0, trph + trpw, 0.0), dtype=np.float64)
