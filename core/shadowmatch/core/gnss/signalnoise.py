"""How noisy a receiver's pseudoranges are, per signal, from the epochs themselves (no truth, no model).

Phones have larger code noise than survey or u-blox receivers, and it differs by signal: L5/E5a (10× the
chipping rate of L1 C/A) is far less noisy than L1, GLONASS G1 noisier than GPS L1. Self-calibration
(:mod:`shadowmatch.core.match.calibration`) learns the σ the matcher uses per constellation; this module reports
it per signal, as SPP's residuals show it.

For every epoch with an SPP fix, each ranged satellite's residual is ``v = pr_corrected_m − |x_sat −
x_fix|``; the receiver clock of its signal group (constellation × band) is removed as the median of the
group's residuals (groups of at least 3). The residual is normalised by the SPP weight model's shape,
``√(1 + 1/sin² el) · 10^(max(0, ref − C/N0)/20)``, so that what remains is σ0, the zenith σ of a strong
signal. The report per signal is the robust scale (1.4826 · MAD) of the normalised residuals, corrected
for the degree of freedom the clock median takes (× √(n/(n − 1)) per group), and the 68th percentile of the
raw residuals. SPP residuals are shrunk by the fix itself (it is fitted to them) and carry multipath and
NLOS delays, so these are descriptive numbers, not an error model; their ratios across signals are what
the matcher's per-signal σ would use.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from shadowmatch.core.geodesy import geodetic_to_ecef
from shadowmatch.core.obs.observations import Epoch

__all__ = ["SignalNoise", "signal_noise"]


@dataclass(frozen=True)
class SignalNoise:
    """One signal's pseudorange noise: ``signal`` (``'G 1C'``, ``'E 5Q'``, …), residuals used ``n``, the
    robust zenith σ0 of a strong signal ``sigma0_m`` [m], the 68th percentile of |residual| ``p68_m`` [m]
    and the median C/N0 ``cn0_median_dbhz``."""

    signal: str
    n: int
    sigma0_m: float
    p68_m: float
    cn0_median_dbhz: float


def signal_noise(epochs: Iterable[Epoch], *, cn0_ref_dbhz: float = 45.0, min_el_deg: float = 10.0,
                 only_spp: bool = True) -> dict[str, SignalNoise]:
    """Per signal, the pseudorange noise of ``epochs`` (see the module docstring); signals with fewer than
    10 residuals are left out. ``only_spp``: use epochs whose initial fix is our SPP (``source='spp'``)."""
    z_by: dict[str, list[float]] = defaultdict(list)
    v_by: dict[str, list[float]] = defaultdict(list)
    c_by: dict[str, list[float]] = defaultdict(list)
    for e in epochs:
        f = e.fix
        if f is None or (only_spp and f.source != "spp") or f.h_m is None:
            continue
        x = np.array(geodetic_to_ecef(f.lat_deg, f.lon_deg, f.h_m), dtype=np.float64)
        groups: dict[str, list[tuple[str, float, float, float]]] = defaultdict(list)
        for s in e.satellites:
            if s.pr_corrected_m is None or s.sat_ecef_m is None or not s.tracked or s.el_deg < min_el_deg:
                continue
            band = (s.signal or "1")[:1]
            key = f"{s.constellation.value} {s.signal or '?'}"
            v = s.pr_corrected_m - float(np.linalg.norm(np.asarray(s.sat_ecef_m) - x))
            cn0 = s.cn0_dbhz if s.cn0_dbhz is not None else cn0_ref_dbhz - 10.0
            shape = math.sqrt(1.0 + 1.0 / math.sin(math.radians(max(s.el_deg, 1.0))) ** 2) * 10.0 ** (
                max(0.0, cn0_ref_dbhz - cn0) / 20.0)
            groups[f"{s.constellation.value}{band}"].append((key, v, shape, cn0))
        for rows in groups.values():
            if len(rows) < 3:
                continue
            clk = float(np.median([r[1] for r in rows]))
            dof = math.sqrt(len(rows) / (len(rows) - 1.0))
            for key, v, shape, cn0 in rows:
                z_by[key].append((v - clk) / shape * dof)
                v_by[key].append(abs(v - clk) * dof)
                c_by[key].append(cn0)
    out: dict[str, SignalNoise] = {}
    for key in sorted(z_by):
        z = np.asarray(z_by[key])
        if z.size < 10:
            continue
        mad = float(np.median(np.abs(z - np.median(z))))
        out[key] = SignalNoise(key, int(z.size), 1.4826 * mad, float(np.percentile(v_by[key], 68.0)),
                               float(np.median(c_by[key])))
    return out
