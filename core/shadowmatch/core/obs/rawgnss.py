"""Android raw GNSS measurements (``GnssClock`` + ``GnssMeasurement``) → pseudoranges, and with broadcast
navigation data → :class:`~shadowmatch.core.obs.observations.Epoch` objects with corrected pseudoranges.

The method is Google's (GPS Measurement Tools, ``ProcessGnssMeas.m``) and the GSA/EUSPA white paper *Using
GNSS Raw Measurements on Android devices* (2017, §2.4–2.5); gnss_lib_py implements the same and the tests
compare against it. Field names are Android's, as ``GnssLogger`` writes them in its ``Raw`` lines
(``TimeNanos``, ``FullBiasNanos``, ``ReceivedSvTimeNanos``, …; the Java getters without ``get``).

- **Receive time** (GPS time) ``t_rx = TimeNanos + TimeOffsetNanos − (FullBiasNanos + BiasNanos)`` [ns],
  with each epoch's own ``FullBiasNanos``/``BiasNanos`` (``bias='epoch'``: an epoch's pseudoranges need
  nothing from other epochs, so one epoch sent alone is processed as in a batch) or with those of the first
  epoch after each clock discontinuity (``bias='first'``, as GPS Measurement Tools and gnss_lib_py do: the
  receiver clock then drifts through the pseudoranges, as in a hardware receiver's). The integer parts are
  added as integers: ``FullBiasNanos`` (~1.3e18) is far beyond float64's exact integers.
- **Transmit time** ``ReceivedSvTimeNanos``, in each constellation's time scale and period: GPS, QZSS,
  Galileo: time of week; BeiDou: time of week in BDT (GPST − 14 s); GLONASS: time of day in GLONASS time
  (UTC(SU) + 3 h, i.e. GPST − leap seconds + 3 h, ``LeapSecond`` if the clock gives it, else the leap
  second table); Galileo with only the E1C/E5a secondary code locked: time within the 100 ms code period.
  The receive time is reduced to the same period and the difference wrapped into ± half a period, which
  handles the week (and day) rollover between transmission and reception.
- **State** bits decide whether a measurement has a full pseudorange: code lock and TOW decoded/known
  (GPS, QZSS, BeiDou, Galileo), TOD decoded/known (GLONASS), or the Galileo secondary-code lock; a set
  ``STATE_MSEC_AMBIGUOUS`` rejects it. Rejections are counted by reason in
  :class:`~shadowmatch.core.obs.observations.ReadStats` (``state_no_tow``, ``state_no_tod``, …).
- ``PseudorangeRateMetersPerSecond`` becomes the row's Doppler (``−rate · f / c``, so the epoch builder
  forms the same range rate as from RINEX Doppler); ``CarrierFrequencyHz`` chooses the band, and L5-band
  signals (GPS/QZSS L5, Galileo E5a, BeiDou B2a) are separate rows (``C5Q``, ``C5X``, …: ``CodeType`` when
  given); ``FullInterSignalBiasNanos``, when given, is removed (Android: corrected = raw − ISB);
  ``MultipathIndicator`` = 1 (detected) multiplies the row's SPP variance by :data:`MULTIPATH_VAR_FACTOR`;
  ``HardwareClockDiscontinuityCount`` restarts the reference of ``bias='first'`` and is counted.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from importlib import resources
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import Nav
from shadowmatch.core.gnss.obstable import ObsTable
from shadowmatch.core.gnss.orbits import CLIGHT_MPS
from shadowmatch.core.gnss.spp import SppOptions, SppSolution
from shadowmatch.core.obs.observations import (
    GPS_EPOCH,
    Epoch,
    InitialFix,
    ReadStats,
    gps_millis_to_utc,
    utc_to_gps_millis,
)

__all__ = [
    "ANDROID_CONSTELLATION_LETTER",
    "MULTIPATH_VAR_FACTOR",
    "STATE",
    "GnssClock",
    "GnssMeasurement",
    "RawEpoch",
    "RawPseudorange",
    "ephemeris_gaps",
    "pixel4_example",
    "raw_epochs_to_epochs",
    "raw_pseudoranges",
    "raw_table",
]

ANDROID_CONSTELLATION_LETTER: dict[int, str] = {1: "G", 2: "S", 3: "R", 4: "J", 5: "C", 6: "E", 7: "I"}
"""Android ``GnssStatus.CONSTELLATION_*`` → RINEX system letter."""

STATE: dict[str, int] = {
    "CODE_LOCK": 1, "BIT_SYNC": 2, "SUBFRAME_SYNC": 4, "TOW_DECODED": 8, "MSEC_AMBIGUOUS": 16,
    "SYMBOL_SYNC": 32, "GLO_STRING_SYNC": 64, "GLO_TOD_DECODED": 128, "BDS_D2_BIT_SYNC": 256,
    "BDS_D2_SUBFRAME_SYNC": 512, "GAL_E1BC_CODE_LOCK": 1024, "GAL_E1C_2ND_CODE_LOCK": 2048,
    "GAL_E1B_PAGE_SYNC": 4096, "SBAS_SYNC": 8192, "TOW_KNOWN": 16384, "GLO_TOD_KNOWN": 32768,
    "2ND_CODE_LOCK": 65536,
}
"""``GnssMeasurement.STATE_*`` bits."""

MULTIPATH_VAR_FACTOR = 4.0
"""SPP variance factor of a measurement whose ``MultipathIndicator`` is 1 (multipath detected): σ × 2."""
MAX_SV_TIME_UNCERTAINTY_NS = 500.0
"""Measurements with a larger ``ReceivedSvTimeUncertaintyNanos`` (150 m) are not used (gnss_lib_py's
default filter)."""
MAX_BIAS_UNCERTAINTY_NS = 1.0e4
"""Epochs whose ``BiasUncertaintyNanos`` is larger (10 µs: satellites move ~1 cm meanwhile) are not used."""

_NS_WEEK = 604_800 * 10**9
_NS_DAY = 86_400 * 10**9
_NS_100MS = 100_000_000
_NS_BDT_MINUS_GPST = -14 * 10**9
_NS_GLOT_MINUS_UTC = 3 * 3600 * 10**9
_NS_2000 = 630_720_013 * 10**9
"""2000-01-01 in GPS time [ns since 1980-01-06]."""
_NS_2100 = 3_786_480_000 * 10**9
_MAX_I64 = 2**63 - 1

_DEFAULT_ATTRIBUTE: dict[tuple[str, str], str] = {
    ("G", "1"): "C", ("G", "5"): "Q", ("J", "1"): "C", ("J", "5"): "Q", ("R", "1"): "C",
    ("E", "1"): "C", ("E", "5"): "Q", ("C", "2"): "I", ("C", "1"): "P", ("C", "5"): "P",
}
"""RINEX attribute (the third character of the code) of a band's signal when ``CodeType`` is not given."""


def _finite(v: float | None, name: str) -> float | None:
    if v is not None and not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {v}")
    return v


_NS = "[ns]"


class GnssClock(BaseModel):
    """Android ``GnssClock`` of one epoch (names as Android spells them). Only ``TimeNanos`` and
    ``FullBiasNanos`` are required; the other fields are read where given."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    TimeNanos: Annotated[int, Field(strict=True, ge=0, le=_MAX_I64, description=(
        f"receiver hardware clock {_NS} (a JSON integer)"))]
    FullBiasNanos: Annotated[int, Field(strict=True, ge=-_MAX_I64, lt=0, description=(
        f"hardware clock minus GPS time since 1980-01-06, whole nanoseconds (negative) {_NS}; send it as a "
        "JSON integer: it is beyond what a double holds exactly"))]
    BiasNanos: Annotated[float, Field(ge=-1.0e9, le=1.0e9, description=f"sub-nanosecond part of the bias {_NS}")] = 0.0
    BiasUncertaintyNanos: Annotated[float | None, Field(ge=0.0, le=1.0e18, description=_NS)] = None
    DriftNanosPerSecond: Annotated[float | None, Field(ge=-1.0e9, le=1.0e9, description="[ns/s]")] = None
    DriftUncertaintyNanosPerSecond: Annotated[float | None, Field(ge=0.0, le=1.0e9, description="[ns/s]")] = None
    HardwareClockDiscontinuityCount: Annotated[int | None, Field(ge=0, le=_MAX_I64)] = None
    LeapSecond: Annotated[int | None, Field(ge=0, le=100, description="GPS − UTC [s]")] = None
    TimeUncertaintyNanos: Annotated[float | None, Field(ge=0.0, le=1.0e18, description=_NS)] = None
    ElapsedRealtimeNanos: Annotated[int | None, Field(ge=0, le=_MAX_I64, description="accepted, not used")] = None
    ElapsedRealtimeUncertaintyNanos: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None
    ReferenceConstellationTypeForIsb: Annotated[int | None, Field(ge=0, le=7, description="accepted, not used")] = None
    ReferenceCarrierFrequencyHzForIsb: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None
    ReferenceCodeTypeForIsb: Annotated[str | None, Field(max_length=16, description="accepted, not used")] = None

    @field_validator("BiasNanos", "BiasUncertaintyNanos", "DriftNanosPerSecond", "DriftUncertaintyNanosPerSecond",
                     "TimeUncertaintyNanos", "ElapsedRealtimeUncertaintyNanos", "ReferenceCarrierFrequencyHzForIsb")
    @classmethod
    def _check_finite(cls, v: float | None, info: Any) -> float | None:
        return _finite(v, info.field_name)

    @model_validator(mode="after")
    def _check_time(self) -> GnssClock:
        t_ns = self.TimeNanos - self.FullBiasNanos
        if not _NS_2000 <= t_ns < _NS_2100:
            raise ValueError(f"TimeNanos − FullBiasNanos = {t_ns} ns is not a GPS time between 2000 and 2100 "
                             "(GPS time = TimeNanos − FullBiasNanos, ns since 1980-01-06)")
        return self

    def gps_time_ns(self) -> int:
        """``TimeNanos − FullBiasNanos`` [ns since 1980-01-06, GPS time] (whole nanoseconds)."""
        return self.TimeNanos - self.FullBiasNanos

    def utc(self) -> datetime:
        """The epoch's UTC instant (to the millisecond)."""
        return gps_millis_to_utc((self.gps_time_ns() - self.BiasNanos) / 1.0e6)


class GnssMeasurement(BaseModel):
    """Android ``GnssMeasurement`` of one signal (names as Android spells them)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    Svid: Annotated[int, Field(ge=1, le=206, description="satellite id (GLONASS: slot 1–24, or 93–106: FCN + 100)")]
    ConstellationType: Annotated[int, Field(ge=0, le=7, description=(
        "1 GPS, 2 SBAS, 3 GLONASS, 4 QZSS, 5 BeiDou, 6 Galileo, 7 NavIC (0 unknown)"))]
    State: Annotated[int, Field(ge=0, le=2**31 - 1, description="STATE_* bits (code lock, TOW decoded, …)")]
    ReceivedSvTimeNanos: Annotated[int, Field(strict=True, ge=0, le=_NS_WEEK, description=(
        f"transmit time in the constellation's time scale: time of week (GLONASS: of day) {_NS} (a JSON integer)"))]
    TimeOffsetNanos: Annotated[float, Field(ge=-1.0e9, le=1.0e9, description=f"measurement time − TimeNanos {_NS}")] = 0.0
    ReceivedSvTimeUncertaintyNanos: Annotated[float | None, Field(ge=0.0, le=1.0e18, description=_NS)] = None
    Cn0DbHz: Annotated[float | None, Field(ge=0.0, le=100.0, description="[dB-Hz]")] = None
    BasebandCn0DbHz: Annotated[float | None, Field(ge=0.0, le=100.0, description="[dB-Hz], accepted, not used")] = None
    PseudorangeRateMetersPerSecond: Annotated[float | None, Field(ge=-1.0e5, le=1.0e5, description=(
        "uncorrected pseudorange rate (receiver and satellite clock drifts included) [m/s]"))] = None
    PseudorangeRateUncertaintyMetersPerSecond: Annotated[float | None, Field(ge=0.0, description="[m/s]")] = None
    AccumulatedDeltaRangeState: Annotated[int | None, Field(ge=0, le=2**31 - 1, description="accepted, not used")] = None
    AccumulatedDeltaRangeMeters: Annotated[float | None, Field(description="[m], accepted, not used")] = None
    AccumulatedDeltaRangeUncertaintyMeters: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None
    CarrierFrequencyHz: Annotated[float | None, Field(ge=1.0e9, le=2.0e9, description=(
        "carrier frequency [Hz] (absent: the constellation's L1-band signal)"))] = None
    CarrierCycles: Annotated[int | None, Field(description="accepted, not used")] = None
    CarrierPhase: Annotated[float | None, Field(description="accepted, not used")] = None
    CarrierPhaseUncertainty: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None
    MultipathIndicator: Annotated[int | None, Field(ge=0, le=2, description="0 unknown, 1 detected, 2 not detected")] = None
    SnrInDb: Annotated[float | None, Field(description="[dB], accepted, not used")] = None
    AgcDb: Annotated[float | None, Field(description="[dB], accepted, not used")] = None
    CodeType: Annotated[str | None, Field(max_length=16, description="'C', 'Q', 'I', 'X', 'P', … (RINEX attribute)")] = None
    FullInterSignalBiasNanos: Annotated[float | None, Field(ge=-1.0e6, le=1.0e6, description=(
        f"inter-signal bias, removed when given (corrected = raw − ISB) {_NS}"))] = None
    FullInterSignalBiasUncertaintyNanos: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None
    SatelliteInterSignalBiasNanos: Annotated[float | None, Field(description="accepted, not used")] = None
    SatelliteInterSignalBiasUncertaintyNanos: Annotated[float | None, Field(ge=0.0, description="accepted, not used")] = None

    @field_validator("TimeOffsetNanos", "ReceivedSvTimeUncertaintyNanos", "Cn0DbHz", "BasebandCn0DbHz",
                     "PseudorangeRateMetersPerSecond", "PseudorangeRateUncertaintyMetersPerSecond",
                     "AccumulatedDeltaRangeMeters", "AccumulatedDeltaRangeUncertaintyMeters", "CarrierFrequencyHz",
                     "CarrierPhase", "CarrierPhaseUncertainty", "SnrInDb", "AgcDb", "FullInterSignalBiasNanos",
                     "FullInterSignalBiasUncertaintyNanos", "SatelliteInterSignalBiasNanos",
                     "SatelliteInterSignalBiasUncertaintyNanos")
    @classmethod
    def _check_finite(cls, v: float | None, info: Any) -> float | None:
        return _finite(v, info.field_name)


def pixel4_example() -> dict[str, Any]:
    """A real raw epoch as JSON: the Pixel 4's ``Raw`` epoch of 2020-05-14 22:10:45 UTC in Mountain View
    (Google Smartphone Decimeter Challenge 2021, via gnss_lib_py's test data, MIT licence): 29 signals of
    GPS L1/L5, GLONASS G1 and Galileo E1/E5a. The OpenAPI example of :class:`RawEpoch`."""
    text = resources.files("shadowmatch.core.obs").joinpath("pixel4_raw_epoch.json").read_text(encoding="utf-8")
    ex: dict[str, Any] = json.loads(text)["epoch"]
    return ex


def _schema_examples(schema: dict[str, Any]) -> None:
    schema["examples"] = [pixel4_example()]


class RawEpoch(BaseModel):
    """One epoch of Android raw measurements: the clock, its measurements, optionally the phone's own fix
    (used where our SPP finds none)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra=_schema_examples)

    clock: GnssClock
    measurements: Annotated[list[GnssMeasurement], Field(min_length=1, description=(
        "one per signal (the server takes at most SHADOWMATCH_MAX_SATELLITES)"))]
    fix: InitialFix | None = Field(default=None, description="the phone's fix (Location), used when SPP has none")


@dataclass(frozen=True)
class RawPseudorange:
    """What :func:`raw_pseudoranges` makes of one measurement: its RINEX system letter, PRN and code, the
    pseudorange [m] (NaN when not usable, with ``reason``), the receive time [GPS s], carrier [Hz]."""

    sys: str
    prn: int
    code: str
    pr_m: float
    t_rx_gps_s: float
    freq_hz: float
    reason: str | None = None


_TRACKED_WITHOUT_PR = frozenset({"state_no_tow", "state_no_tod", "state_msec_ambiguous", "sv_time_uncertain",
                                 "pr_out_of_range"})
"""Reasons a measurement has no pseudorange while its signal is tracked: it stays in the table (C/N0, no
pseudorange), as a RINEX row with C/N0 and no code observation does."""


def _prn(sys: str, svid: int) -> int | None:
    """The RINEX PRN of an Android svid (None: GLONASS frequency-channel ids 93–106, slot unknown)."""
    if sys == "J":
        return svid - 192 if 193 <= svid <= 202 else (svid if 1 <= svid <= 10 else None)
    if sys == "R":
        return svid if 1 <= svid <= 24 else None
    return svid if 1 <= svid <= 99 else None


def _band(sys: str, f_hz: float) -> str | None:
    """The RINEX band digit of a carrier (``'1'``, ``'2'``, ``'5'``), or None when it is not one we read."""
    f = f_hz / 1e6
    if abs(f - 1176.45) < 5.0:
        return "5" if sys in "GJEC" else None
    if sys == "R":
        return "1" if 1590.0 < f < 1615.0 else None
    if sys == "C" and abs(f - 1561.098) < 2.0:
        return "2"
    return "1" if abs(f - 1575.42) < 5.0 else None


def _default_freq_hz(sys: str) -> float:
    return 1561.098e6 if sys == "C" else 1602.0e6 if sys == "R" else 1575.42e6


def _wrap(d_ns: int, period_ns: int) -> int:
    """``d_ns`` reduced into [−period/2, period/2)."""
    return (d_ns + period_ns // 2) % period_ns - period_ns // 2


def _leap_s(clock: GnssClock, t_gps_ns: int) -> int:
    if clock.LeapSecond is not None:
        return clock.LeapSecond
    gps_s = t_gps_ns / 1e9
    utc_approx = gps_millis_to_utc(gps_s * 1000.0)
    return round(utc_to_gps_millis(utc_approx) / 1000.0 - (utc_approx - GPS_EPOCH).total_seconds())


def _travel_ns(sys: str, m: GnssMeasurement, t_rx_ns: int, leap_s: int) -> tuple[int | None, str | None]:
    """Whole-nanosecond travel time of one measurement (None with the reason when the State allows none)."""
    st = m.State
    if st & STATE["MSEC_AMBIGUOUS"]:
        return None, "state_msec_ambiguous"
    if sys == "R":
        if not st & STATE["CODE_LOCK"] or not st & (STATE["GLO_TOD_DECODED"] | STATE["GLO_TOD_KNOWN"]):
            return None, "state_no_tod"
        t = (t_rx_ns - leap_s * 10**9 + _NS_GLOT_MINUS_UTC) % _NS_DAY
        return _wrap(t - m.ReceivedSvTimeNanos, _NS_DAY), None
    tow_ok = bool(st & (STATE["TOW_DECODED"] | STATE["TOW_KNOWN"]))
    if sys == "E" and not tow_ok:
        if st & (STATE["GAL_E1C_2ND_CODE_LOCK"] | STATE["2ND_CODE_LOCK"]):
            return _wrap(t_rx_ns % _NS_100MS - m.ReceivedSvTimeNanos % _NS_100MS, _NS_100MS) % _NS_100MS, None
        return None, "state_no_tow"
    if not tow_ok or not st & (STATE["CODE_LOCK"] | STATE["GAL_E1BC_CODE_LOCK"]):
        return None, "state_no_tow"
    t = t_rx_ns + (_NS_BDT_MINUS_GPST if sys == "C" else 0)
    return _wrap(t % _NS_WEEK - m.ReceivedSvTimeNanos, _NS_WEEK), None


def _measurement_pr(
    clock: GnssClock, m: GnssMeasurement, ref: tuple[int, float], isb: bool = True
) -> RawPseudorange:
    """The pseudorange of one measurement with the receive-time reference ``ref`` = (FullBiasNanos,
    BiasNanos) used; ``isb``: remove ``FullInterSignalBiasNanos`` when given."""
    sys = ANDROID_CONSTELLATION_LETTER.get(m.ConstellationType, "")
    f_hz = m.CarrierFrequencyHz if m.CarrierFrequencyHz is not None else _default_freq_hz(sys)
    t_rx_int = clock.TimeNanos - ref[0]
    t_rx_frac = m.TimeOffsetNanos - ref[1]
    t_rx_s = (t_rx_int + t_rx_frac) / 1e9

    def bad(reason: str, prn: int = 0, code: str = "") -> RawPseudorange:
        return RawPseudorange(sys or "?", prn, code, math.nan, t_rx_s, f_hz, reason)

    if sys not in ("G", "R", "E", "C", "J"):
        return bad("constellation_not_used")
    prn = _prn(sys, m.Svid)
    if prn is None:
        return bad("glonass_slot_unknown" if sys == "R" else "bad_svid")
    band = _band(sys, f_hz)
    if band is None:
        return bad("band_not_used", prn)
    attr = m.CodeType[:1].upper() if m.CodeType and m.CodeType[:1].isalpha() and len(m.CodeType) == 1 else None
    code = f"C{band}{attr or _DEFAULT_ATTRIBUTE.get((sys, band), 'C')}"
    if m.ReceivedSvTimeUncertaintyNanos is not None and m.ReceivedSvTimeUncertaintyNanos > MAX_SV_TIME_UNCERTAINTY_NS:
        return bad("sv_time_uncertain", prn, code)
    # whole nanoseconds as integers, the fractions (TimeOffsetNanos − BiasNanos) added as a float
    travel, reason = _travel_ns(sys, m, t_rx_int, _leap_s(clock, t_rx_int))
    if travel is None:
        return bad(reason or "state", prn, code)
    travel_ns = travel + t_rx_frac
    if isb and m.FullInterSignalBiasNanos is not None:
        travel_ns -= m.FullInterSignalBiasNanos
    pr = travel_ns * 1e-9 * CLIGHT_MPS
    if not 1.0e7 < pr < 6.0e7:
        return bad("pr_out_of_range", prn, code)
    return RawPseudorange(sys, prn, code, pr, t_rx_s, f_hz)


def _references(epochs: Sequence[RawEpoch], bias: Literal["epoch", "first"]) -> list[tuple[int, float]]:
    """(FullBiasNanos, BiasNanos) each epoch's receive time is formed with: its own (``'epoch'``), or the
    first epoch's since the last change of ``HardwareClockDiscontinuityCount`` (``'first'``)."""
    if bias not in ("epoch", "first"):
        raise ValueError(f"bias must be 'epoch' or 'first', got {bias!r}")
    out: list[tuple[int, float]] = []
    ref: tuple[int, float] | None = None
    last_disc: int | None = None
    for ep in epochs:
        c = ep.clock
        disc = c.HardwareClockDiscontinuityCount
        if bias == "epoch" or ref is None or disc != last_disc:
            ref = (c.FullBiasNanos, c.BiasNanos)
        last_disc = disc
        out.append(ref)
    return out


def raw_pseudoranges(
    epochs: Sequence[RawEpoch], *, bias: Literal["epoch", "first"] = "epoch", inter_signal_bias: bool = True
) -> list[list[RawPseudorange]]:
    """Per epoch, per measurement (in order), the pseudorange it gives (see the module docstring).
    ``inter_signal_bias=False`` leaves ``FullInterSignalBiasNanos`` in (the raw pseudorange, as GnssLogger's
    RINEX writer and gnss_lib_py give it)."""
    return [[_measurement_pr(ep.clock, m, ref, inter_signal_bias) for m in ep.measurements]
            for ep, ref in zip(epochs, _references(epochs, bias), strict=True)]


def raw_table(
    epochs: Sequence[RawEpoch],
    *,
    bias: Literal["epoch", "first"] = "epoch",
    source: str = "raw",
    stats: ReadStats | None = None,
) -> ObsTable:
    """An :class:`ObsTable` of the usable measurements of ``epochs`` (every epoch kept, in order, also one
    without usable measurements). Rejected measurements and epochs are counted in ``stats`` by reason."""
    st = stats if stats is not None else ReadStats()
    t_ep: list[float] = []
    ep_i: list[int] = []
    sy: list[str] = []
    pn: list[int] = []
    prs: list[float] = []
    cn: list[float] = []
    cd: list[str] = []
    dop: list[float] = []
    fq: list[float] = []
    vf: list[float] = []
    last_disc: int | None = None
    refs = _references(epochs, bias)
    for k, (ep, prl) in enumerate(zip(epochs, raw_pseudoranges(epochs, bias=bias), strict=True)):
        c = ep.clock
        t_ep.append(((c.TimeNanos - refs[k][0]) - refs[k][1]) / 1e9)
        disc = c.HardwareClockDiscontinuityCount
        if k and disc is not None and last_disc is not None and disc != last_disc:
            st.skip("clock_discontinuity")  # counted, not skipped: no pseudorange depends on an earlier epoch
        last_disc = disc
        if c.BiasUncertaintyNanos is not None and c.BiasUncertaintyNanos > MAX_BIAS_UNCERTAINTY_NS:
            st.skip("clock_bias_uncertain", len(ep.measurements))
            continue
        seen: set[tuple[str, int, str]] = set()
        for m, r in zip(ep.measurements, prl, strict=True):
            if r.reason is not None:
                st.skip(r.reason)
                if r.reason not in _TRACKED_WITHOUT_PR or m.Cn0DbHz is None or m.Cn0DbHz <= 0:
                    continue  # a signal without a pseudorange still counts as tracked (its C/N0)
            key = (r.sys, r.prn, r.code[:2])
            if key in seen:
                st.skip("duplicate_signal")
                continue
            seen.add(key)
            if r.reason is None:
                st.records += 1
            ep_i.append(k)
            sy.append(r.sys)
            pn.append(r.prn)
            prs.append(r.pr_m)
            cn.append(m.Cn0DbHz if m.Cn0DbHz is not None and m.Cn0DbHz > 0 else math.nan)
            cd.append(r.code)
            rate = m.PseudorangeRateMetersPerSecond
            dop.append(-rate * r.freq_hz / CLIGHT_MPS if rate is not None else math.nan)
            fq.append(r.freq_hz)
            vf.append(MULTIPATH_VAR_FACTOR if m.MultipathIndicator == 1 else 1.0)
    st.lines += sum(len(e.measurements) for e in epochs)
    return ObsTable(
        t_gps_s=np.array(t_ep, dtype=np.float64), epoch=np.array(ep_i, dtype=np.int64),
        sys=np.array(sy, dtype="<U1"), prn=np.array(pn, dtype=np.int64), pr_m=np.array(prs, dtype=np.float64),
        cn0_dbhz=np.array(cn, dtype=np.float64), code=np.array(cd, dtype="<U3"),
        doppler_hz=np.array(dop, dtype=np.float64), source=source, freq_hz=np.array(fq, dtype=np.float64),
        var_factor=np.array(vf, dtype=np.float64),
    )


def raw_epochs_to_epochs(
    epochs: Sequence[RawEpoch],
    nav: Nav,
    *,
    stats: ReadStats | None = None,
    opts: SppOptions = SppOptions(),
    bias: Literal["epoch", "first"] = "epoch",
    source: str = "raw",
    fallback_fixes: Sequence[InitialFix | None] | None = None,
    solutions: list[SppSolution] | None = None,
    keep_empty: bool = True,
    table: ObsTable | None = None,
) -> list[Epoch]:
    """Epochs for matching from raw measurements and broadcast navigation data: one per raw epoch (in
    order, ``keep_empty``), with azimuth, elevation, C/N0, pseudoranges, corrected pseudoranges, satellite
    positions and range rates, the SPP fix as initial fix (else the epoch's own ``fix``, else
    ``fallback_fixes``) and the Doppler velocity (:func:`~shadowmatch.core.gnss.gnssepochs.epochs_from_tables`).

    ``table``: :func:`raw_table` of ``epochs`` already made (with the same ``bias``). Raises
    :class:`ObservationError` when no measurement is usable or the navigation data covers none.
    """
    from shadowmatch.core.gnss.gnssepochs import epochs_from_tables

    st = stats if stats is not None else ReadStats()
    if table is None:
        table = raw_table(epochs, bias=bias, source=source, stats=st)
    if not np.isfinite(table.pr_m).any():
        raise ObservationError(
            f"{source}: no measurement gives a pseudorange ({st.summary()}): a measurement needs code lock and "
            "its time of week decoded (State bits; GLONASS: time of day), a known constellation and band"
        )
    fb: list[InitialFix | None] = [e.fix for e in epochs]
    if fallback_fixes is not None:
        fb = [a if a is not None else b for a, b in zip(fb, fallback_fixes, strict=True)]
    before = st.lines, st.records
    out = epochs_from_tables(table, nav, st, opts=opts, solutions=solutions, source="android",
                             fallback_fixes=fb, keep_empty=keep_empty)
    st.lines, st.records = before  # epochs_from_tables counts the table's rows again
    return out


def ephemeris_gaps(table: ObsTable, nav: Nav, *, min_satellites: int = 4) -> list[tuple[int, int, int]]:
    """The epochs of ``table`` that the navigation data leaves short: (epoch index, usable measurements,
    those with a valid broadcast ephemeris) for every epoch where fewer than ``min_satellites`` satellites
    have one while some measurement lacks one (an epoch short of measurements is not listed)."""
    from shadowmatch.core.gnss.orbits import MAX_DTOE_S, select_eph

    have = np.zeros(table.prn.size, dtype=bool)
    t_rx = table.t_gps_s[table.epoch]
    for s in np.unique(table.sys):
        s = str(s)
        if s not in MAX_DTOE_S or s not in nav.systems():
            continue
        rows = np.flatnonzero(table.sys == s)
        have[rows] = select_eph(nav, s, table.prn[rows], t_rx[rows]) >= 0
    out: list[tuple[int, int, int]] = []
    for k, sl in enumerate(table.epoch_slices()):
        n = sl.stop - sl.start
        if n == 0:
            continue
        sats = {(str(a), int(b)) for a, b, h in zip(table.sys[sl], table.prn[sl], have[sl], strict=True) if h}
        if len(sats) < min_satellites and not have[sl].all():
            out.append((k, n, int(have[sl].sum())))
    return out
