"""Observation tables (e.g. a RINEX file's) written as Android raw measurements: the JSON schema of
``/v1/match`` checked on real urban pseudoranges (issue: the HK drive through the API as raw JSON).

Each epoch's receive time becomes a ``GnssClock`` (``TimeNanos`` an arbitrary hardware clock,
``FullBiasNanos`` the rest); each row a ``GnssMeasurement`` whose ``ReceivedSvTimeNanos`` (whole
nanoseconds of the constellation's time of week) and ``TimeOffsetNanos`` (the fraction) give back the
row's pseudorange; its Doppler becomes ``PseudorangeRateMetersPerSecond``. A row without a pseudorange
becomes a code-locked measurement without TOW (a tracked signal with C/N0 only), as Android reports one.
"""

from __future__ import annotations

import math

import numpy as np

from shadowmatch.core.gnss.corrections import carrier_hz
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import CLIGHT_MPS
from shadowmatch.core.obs.rawgnss import GnssClock, GnssMeasurement, RawEpoch

__all__ = ["epoch_times_s", "table_to_raw_epochs"]

_CONSTELLATION = {"G": 1, "S": 2, "R": 3, "J": 4, "C": 5, "E": 6, "I": 7}
_WEEK_NS = 604_800 * 10**9
_STATE_TOW = 1 | 2 | 4 | 8 | 16384  # code lock, bit sync, subframe sync, TOW decoded, TOW known
_STATE_GLO = 1 | 2 | 64 | 128 | 32768  # code lock, bit sync, string sync, TOD decoded, TOD known
_HW_CLOCK_NS = 21_091_250_000_000  # any hardware clock reading: the Pixel 4 sample's


def _ns(t_s: float) -> int:
    """``t_s`` [s] as whole nanoseconds, exactly for the float given (no float64 product of 1e18)."""
    whole = math.floor(t_s)
    return whole * 10**9 + round((t_s - whole) * 1e9)


def table_to_raw_epochs(obs: ObsTable, *, leap_s: int = 18) -> list[RawEpoch]:
    """One :class:`RawEpoch` per epoch of ``obs`` (rows without a pseudorange or C/N0 are left out only
    when they have neither)."""
    freq = carrier_hz(obs.sys, obs.code)
    out: list[RawEpoch] = []
    for k, sl in enumerate(obs.epoch_slices()):
        t_ns = _ns(float(obs.t_gps_s[k]))
        clock = GnssClock(TimeNanos=_HW_CLOCK_NS, FullBiasNanos=_HW_CLOCK_NS - t_ns, BiasNanos=0.0,
                          HardwareClockDiscontinuityCount=0, LeapSecond=leap_s)
        meas = []
        for j in range(sl.start, sl.stop):
            sys = str(obs.sys[j])
            pr = float(obs.pr_m[j])
            cn0 = float(obs.cn0_dbhz[j])
            dop = float(obs.doppler_hz[j]) if obs.doppler_hz is not None else math.nan
            f = float(freq[j])
            prn = int(obs.prn[j])
            fields: dict[str, object] = {
                "Svid": prn + 192 if sys == "J" else prn, "ConstellationType": _CONSTELLATION[sys],
                "CarrierFrequencyHz": f, "CodeType": str(obs.code[j])[2:3] or None,
                "Cn0DbHz": cn0 if math.isfinite(cn0) and cn0 > 0 else None,
                "PseudorangeRateMetersPerSecond": -dop * CLIGHT_MPS / f if math.isfinite(dop) else None,
            }
            if math.isfinite(pr) and pr > 0:
                travel_ns = pr / CLIGHT_MPS * 1e9
                whole = math.floor(travel_ns)
                if sys == "R":
                    t_sys = (t_ns - leap_s * 10**9 + 3 * 3600 * 10**9) % (86_400 * 10**9)
                    period = 86_400 * 10**9
                    state = _STATE_GLO
                else:
                    t_sys = (t_ns + (-14 * 10**9 if sys == "C" else 0)) % _WEEK_NS
                    period = _WEEK_NS
                    state = _STATE_TOW
                fields.update(State=state, ReceivedSvTimeNanos=(t_sys - whole) % period,
                              TimeOffsetNanos=travel_ns - whole)
            elif fields["Cn0DbHz"] is not None:
                fields.update(State=1, ReceivedSvTimeNanos=0)
            else:
                continue
            meas.append(GnssMeasurement.model_validate(fields))
        if meas:
            out.append(RawEpoch(clock=clock, measurements=meas))
    return out


def epoch_times_s(epochs: list[RawEpoch]) -> np.ndarray:
    """The receive time of each raw epoch [GPS s]."""
    return np.array([(e.clock.TimeNanos - e.clock.FullBiasNanos - e.clock.BiasNanos) / 1e9 for e in epochs])
