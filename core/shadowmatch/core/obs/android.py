"""Android GnssLogger text logs (``gnss_log_*.txt``) → :class:`Epoch` objects.

GnssLogger writes one record per line, ``Kind,field,field,…``, and documents each kind's columns in
``# Kind,col,col,…`` header comments; the columns changed between app versions (v1.4 … v3.x add
``BasebandCn0DbHz``, ``elapsedRealtimeNanos``, ``CodeType``, …), so this reader maps columns by the header
names and falls back to the v2/v3 order when a header is missing.

- ``Status`` lines (one per signal, grouped by ``UnixTimeMillis``) give azimuth, elevation, C/N0 and
  used-in-fix: each group is an epoch. A signal with C/N0 0 is *not tracked* (its position comes from the
  almanac). The band comes from ``CarrierFrequencyHz`` and is written as the RINEX 3 code of that band's
  usual civil signal (``'1C'``, ``'5Q'``, ``'2I'``, …).
- ``Fix`` lines (providers GPS, FLP, NLP) give the platform's fix: the one nearest each epoch in time
  (within ``FIX_MAX_DT_S``, GPS provider preferred) becomes the epoch's :class:`InitialFix`
  (``accuracy_m`` = Android's 68 % horizontal radius; ``h_m`` = altitude above the WGS84 ellipsoid).
- ``Raw`` lines (GnssClock + GnssMeasurement, one line per signal) carry no azimuth or elevation:
  :func:`read_android_raw_epochs` groups them into :class:`~shadowmatch.core.obs.rawgnss.RawEpoch` objects,
  whose pseudoranges :mod:`shadowmatch.core.obs.rawgnss` forms. With broadcast navigation data
  (``read_android(path, nav=…)``, CLI ``--nav``) the epochs come from the Raw lines: satellite positions,
  azimuth and elevation, corrected pseudoranges and our SPP fix, exactly as from a RINEX file (the
  platform's Fix where SPP has none). Without navigation data the epochs come from the Status lines, and a
  Status satellite takes the pseudorange of the Raw measurement of the same signal within
  ``RAW_MAX_DT_S``. A log with neither Status lines nor navigation data yields epochs that carry the
  platform fix only.
- ``NMEA`` lines are NMEA sentences: :func:`android_nmea_lines` extracts them for the NMEA reader.

Bad lines (wrong field count, unparsable numbers, unknown kinds) are skipped and counted in ``ReadStats``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.observations import (
    Constellation,
    Epoch,
    InitialFix,
    ReadStats,
    SatelliteObs,
    utc_to_gps_millis,
)
from shadowmatch.core.obs.rawgnss import GnssClock, GnssMeasurement, RawEpoch, raw_pseudoranges

if TYPE_CHECKING:
    from shadowmatch.core.gnss.navdata import Nav

__all__ = [
    "ANDROID_CONSTELLATIONS",
    "FIX_MAX_DT_S",
    "android_nmea_lines",
    "android_svid_to_prn",
    "looks_like_android",
    "read_android",
    "read_android_raw",
    "read_android_raw_epochs",
]

log = logging.getLogger(__name__)

FIX_MAX_DT_S = 1.5
"""Largest time difference between an epoch and the Fix attached to it [s]."""
RAW_MAX_DT_S = 0.5
"""Largest time difference between a Status epoch and the Raw epoch whose pseudoranges it takes [s]."""

ANDROID_CONSTELLATIONS: dict[int, Constellation] = {
    1: Constellation.GPS, 2: Constellation.SBAS, 3: Constellation.GLONASS, 4: Constellation.QZSS,
    5: Constellation.BEIDOU, 6: Constellation.GALILEO, 7: Constellation.NAVIC,
}
"""Android ``GnssStatus.CONSTELLATION_*`` numbers."""

_DEFAULT_COLUMNS: dict[str, list[str]] = {
    "Status": ["UnixTimeMillis", "SignalCount", "SignalIndex", "ConstellationType", "Svid", "CarrierFrequencyHz",
               "Cn0DbHz", "AzimuthDegrees", "ElevationDegrees", "UsedInFix", "HasAlmanacData",
               "HasEphemerisData", "BasebandCn0DbHz"],
    "Fix": ["Provider", "LatitudeDegrees", "LongitudeDegrees", "AltitudeMeters", "SpeedMps", "AccuracyMeters",
            "BearingDegrees", "UnixTimeMillis", "SpeedAccuracyMps", "BearingAccuracyDegrees",
            "elapsedRealtimeNanos", "VerticalAccuracyMeters"],
    "Raw": ["utcTimeMillis", "TimeNanos", "LeapSecond", "TimeUncertaintyNanos", "FullBiasNanos", "BiasNanos",
            "BiasUncertaintyNanos", "DriftNanosPerSecond", "DriftUncertaintyNanosPerSecond",
            "HardwareClockDiscontinuityCount", "Svid", "TimeOffsetNanos", "State", "ReceivedSvTimeNanos",
            "ReceivedSvTimeUncertaintyNanos", "Cn0DbHz", "PseudorangeRateMetersPerSecond",
            "PseudorangeRateUncertaintyMetersPerSecond", "AccumulatedDeltaRangeState",
            "AccumulatedDeltaRangeMeters", "AccumulatedDeltaRangeUncertaintyMeters", "CarrierFrequencyHz",
            "CarrierCycles", "CarrierPhase", "CarrierPhaseUncertainty", "MultipathIndicator", "SnrInDb",
            "ConstellationType", "AgcDb"],
}
_KINDS = frozenset({"Raw", "Fix", "Status", "NMEA", "Accel", "Gyro", "Mag", "UncalAccel", "UncalGyro", "UncalMag",
                    "OrientationDeg", "Nav", "Agc", "GameRotationVector", "RotationVector", "Pressure"})


def android_svid_to_prn(constellation: Constellation, svid: int) -> int | None:
    """The RINEX satellite number of an Android svid, or None when it has none (GLONASS FCN-only ids)."""
    if constellation is Constellation.QZSS and 193 <= svid <= 202:
        return svid - 192
    if constellation is Constellation.GLONASS and not 1 <= svid <= 24:
        return None  # 93–106: frequency channel + 100, slot unknown
    return svid if 1 <= svid <= 400 else None


def _band_code(c: Constellation, f_hz: float | None) -> str | None:
    """RINEX 3 code of the usual civil signal on the band at carrier frequency ``f_hz`` [Hz]."""
    if f_hz is None or f_hz <= 0:
        return None
    f = f_hz / 1e6
    if c is Constellation.GLONASS:
        return "1C" if 1590 < f < 1615 else "2C" if 1235 < f < 1255 else None
    if c is Constellation.BEIDOU:
        for f0, code in ((1561.098, "2I"), (1575.42, "1P"), (1176.45, "5P"), (1207.14, "7I"), (1268.52, "6I")):
            if abs(f - f0) < 1.0:
                return code
        return None
    for f0, code in ((1575.42, "1C"), (1176.45, "5Q"), (1227.60, "2L"), (1207.14, "7Q"), (1278.75, "6C")):
        if abs(f - f0) < 1.0:
            return code
    return None


def _iter_records(path: Path, stats: ReadStats) -> Iterator[tuple[str, dict[str, str], int]]:
    """(kind, {column: value}, line number) for each record line; header comments set the columns."""
    cols = {k: list(v) for k, v in _DEFAULT_COLUMNS.items()}
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise ObservationError(f"{path}: cannot read Android GnssLogger file: {exc}") from exc
    for ln, line in enumerate(text.splitlines(), 1):
        stats.lines += 1
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            parts = [p.strip() for p in line.lstrip("#").split(",")]
            if len(parts) > 2 and parts[0] in _KINDS:
                cols[parts[0]] = parts[1:]
            continue
        kind, _, rest = line.partition(",")
        if kind not in _KINDS:
            stats.skip("unknown_record")
            continue
        if kind == "NMEA":
            yield kind, {"sentence": rest}, ln
            continue
        if kind not in cols:
            continue  # sensors: not used
        names = cols[kind]
        vals = rest.split(",")
        if len(vals) < min(len(names), 9):
            stats.skip("truncated")
            continue
        yield kind, dict(zip(names, vals, strict=False)), ln


def _num(d: dict[str, str], k: str) -> float | None:
    """The number in column ``k`` (None when empty or NaN); ValueError when it is not a finite number."""
    v = d.get(k, "")
    if v == "" or v.lower() == "nan":
        return None
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{k} is not a finite number: {v!r}")
    return x


_MIN_UNIX_MS = 315_964_800_000
"""1980-01-06 (the start of GPS time) [ms since 1970]."""
_MAX_UNIX_MS = 4_102_444_800_000
"""2100-01-01 [ms since 1970]."""


def _time_ms(d: dict[str, str], k: str) -> int | None:
    """The Unix time in column ``k`` [ms] (None when empty); ValueError outside 1980–2100 (a corrupt field)."""
    t = _num(d, k)
    if t is None:
        return None
    if not _MIN_UNIX_MS <= t <= _MAX_UNIX_MS:
        raise ValueError(f"{k} {t:.0f} ms is not a time between 1980 and 2100")
    return int(t)


def read_android(path: str | Path, *, stats: ReadStats | None = None, nav: Nav | None = None) -> list[Epoch]:
    """Epochs from a GnssLogger text log (see the module docstring).

    With ``nav`` (broadcast navigation data, :func:`shadowmatch.core.gnss.navdata.read_nav`) and Raw lines: one
    epoch per Raw epoch, built by :func:`shadowmatch.core.obs.rawgnss.raw_epochs_to_epochs`. Otherwise one per
    group of Status lines, each with the nearest Fix and the pseudoranges of the Raw epoch at the same
    time; a log without Status lines gives one epoch per GPS-provider Fix (else per Fix) with no
    satellites. Raises :class:`ObservationError` when the file has neither Status, Fix nor (with ``nav``)
    Raw records.
    """
    p = Path(path)
    st = stats if stats is not None else ReadStats()
    src = f"android:{p.name}"[:64]
    raw_rows: list[dict[str, str]] = []
    groups: dict[int, dict[tuple[Constellation, int, str | None], SatelliteObs]] = {}
    fixes: list[tuple[int, int, InitialFix]] = []  # (t_ms, provider rank, fix)
    velocities: dict[int, tuple[tuple[float, float, float], float | None]] = {}  # id(fix) → (v_enu, σ)
    last_t_ms: int | None = None
    n_status = 0
    for kind, d, ln in _iter_records(p, st):
        try:
            if kind == "Status":
                t = _time_ms(d, "UnixTimeMillis")
                if t is None:
                    if last_t_ms is None:
                        st.skip("status_without_time")
                        continue
                    t_ms = last_t_ms
                else:
                    t_ms = t
                ct = int(d["ConstellationType"])
                c = ANDROID_CONSTELLATIONS.get(ct)
                if c is None:
                    st.skip("unknown_constellation")
                    continue
                prn = android_svid_to_prn(c, int(d["Svid"]))
                az = _num(d, "AzimuthDegrees")
                el = _num(d, "ElevationDegrees")
                cn0 = _num(d, "Cn0DbHz")
                if prn is None or az is None or el is None:
                    st.skip("sat_without_position")
                    continue
                tracked = cn0 is not None and cn0 > 0.0
                sig = _band_code(c, _num(d, "CarrierFrequencyHz"))
                sat = SatelliteObs(
                    constellation=c, prn=prn, signal=sig, az_deg=az % 360.0, el_deg=el,
                    cn0_dbhz=min(cn0, 70.0) if tracked and cn0 is not None else None, tracked=tracked,
                )
                groups.setdefault(t_ms, {})[(c, prn, sig)] = sat
                n_status += 1
            elif kind == "Fix":
                lat, lon = _num(d, "LatitudeDegrees"), _num(d, "LongitudeDegrees")
                t = _time_ms(d, "UnixTimeMillis")
                if lat is None or lon is None or t is None:
                    st.skip("bad_field")
                    continue
                acc = _num(d, "AccuracyMeters")
                prov = d.get("Provider", "").upper()
                fix = InitialFix(
                    lat_deg=lat, lon_deg=lon, h_m=_num(d, "AltitudeMeters"),
                    accuracy_m=acc if acc is not None and acc > 0 else None, source="android",
                )
                fixes.append((t, {"GPS": 0, "FLP": 1}.get(prov, 2), fix))
                vel = _fix_velocity(d)
                if vel is not None:
                    velocities[id(fix)] = vel
                last_t_ms = t
            elif kind == "Raw":
                t = _time_ms(d, "utcTimeMillis")
                if t is not None:
                    last_t_ms = t
                raw_rows.append(d)
            else:
                continue
            st.records += 1
        except (ValueError, KeyError) as exc:
            st.skip("bad_field")
            log.debug("%s line %d: %s record skipped: %s", p, ln, kind, exc)
    fixes.sort(key=lambda x: (x[0], x[1]))
    raw = _raw_epochs(raw_rows, st) if raw_rows else []
    if nav is not None and raw:
        return _raw_path(raw, nav, fixes, st, src)
    if nav is not None:
        log.warning("%s: navigation data given but no usable Raw lines: epochs from the Status/Fix lines", p)
    if not groups and not fixes:
        raise ObservationError(
            f"{p}: no Status or Fix records (an Android GnssLogger log needs Status lines for azimuth, "
            "elevation and C/N0, or Fix lines for the platform fix, or Raw lines with navigation data)"
        )
    out: list[Epoch] = []
    if groups:
        _add_raw_pseudoranges(groups, raw)
        for t_ms in sorted(groups):
            nf = _nearest_fix(fixes, t_ms)
            v_enu, v_sig = velocities.get(id(nf), (None, None)) if nf is not None else (None, None)
            out.append(Epoch(utc=datetime.fromtimestamp(t_ms / 1000.0, tz=UTC),
                             satellites=list(groups[t_ms].values()), fix=nf, source=src,
                             velocity_enu_mps=v_enu, velocity_sigma_mps=v_sig))
    else:
        log.warning("%s: no Status lines: epochs carry the platform fix only (Raw measurements need "
                    "navigation data for azimuth and elevation: --nav)", p)
        best = min(r for _, r, _ in fixes)
        seen: set[int] = set()
        for t_ms, r, fix in fixes:
            if r == best and t_ms in seen:
                st.skip("repeated_fix")  # one epoch per instant: the first Fix of that millisecond
            elif r == best:
                seen.add(t_ms)
                v_enu, v_sig = velocities.get(id(fix), (None, None))
                out.append(Epoch(utc=datetime.fromtimestamp(t_ms / 1000.0, tz=UTC), fix=fix, source=src,
                                 velocity_enu_mps=v_enu, velocity_sigma_mps=v_sig))
    st.epochs += len(out)
    return out


def _fix_velocity(d: dict[str, str]) -> tuple[tuple[float, float, float], float | None] | None:
    """Horizontal velocity east/north/up [m/s] and its 1-σ per component from a Fix record's speed,
    bearing and speed accuracy (None when speed or bearing is missing or out of range)."""
    v = _num(d, "SpeedMps")
    if v is None or not 0.0 <= v <= 200.0:
        return None
    acc = _num(d, "SpeedAccuracyMps")
    sig = min(acc, 100.0) if acc is not None and 0.0 < acc else None
    if v == 0.0:
        return (0.0, 0.0, 0.0), sig
    b = _num(d, "BearingDegrees")
    if b is None or not 0.0 <= b <= 360.0:
        return None
    t = math.radians(b)
    return (v * math.sin(t), v * math.cos(t), 0.0), sig


def _nearest_fix(fixes: list[tuple[int, int, InitialFix]], t_ms: int) -> InitialFix | None:
    best: tuple[int, float, InitialFix] | None = None
    for ft, rank, fix in fixes:
        dt = abs(ft - t_ms) / 1000.0
        if dt <= FIX_MAX_DT_S and (best is None or (rank, dt) < (best[0], best[1])):
            best = (rank, dt, fix)
    return None if best is None else best[2]


_CLOCK_INT = ("TimeNanos", "FullBiasNanos", "HardwareClockDiscontinuityCount", "LeapSecond", "ElapsedRealtimeNanos")
_MEAS_INT = ("Svid", "ConstellationType", "State", "ReceivedSvTimeNanos", "AccumulatedDeltaRangeState",
             "MultipathIndicator", "CarrierCycles")
_CLOCK_FIELDS = tuple(GnssClock.model_fields)
_MEAS_FIELDS = tuple(GnssMeasurement.model_fields)


def _raw_value(k: str, v: str, ints: tuple[str, ...]) -> Any:
    """A Raw column's value as the model takes it (None when empty); ValueError when unparsable."""
    if v == "" or v.lower() == "nan":
        return None
    if k == "CodeType" or k == "ReferenceCodeTypeForIsb":
        return v
    if k in ints:
        try:
            return int(v)
        except ValueError:
            x = float(v)
            if not math.isfinite(x) or x != int(x):
                raise ValueError(f"{k} is not an integer: {v!r}") from None
            return int(x)
    return float(v)


def _raw_epochs(rows: list[dict[str, str]], st: ReadStats) -> list[RawEpoch]:
    """Raw records grouped into epochs (consecutive lines of one TimeNanos and bias): clock from the first
    line, one measurement per line. Lines or epochs that do not validate are skipped and counted."""
    out: list[RawEpoch] = []
    i = 0
    while i < len(rows):
        key = (rows[i].get("TimeNanos"), rows[i].get("FullBiasNanos"), rows[i].get("BiasNanos"))
        j = i
        while j < len(rows) and (rows[j].get("TimeNanos"), rows[j].get("FullBiasNanos"), rows[j].get("BiasNanos")) == key:
            j += 1
        group, i = rows[i:j], j
        try:
            cvals = {k: _raw_value(k, group[0][k], _CLOCK_INT) for k in _CLOCK_FIELDS if k in group[0]}
            if cvals.get("FullBiasNanos") is None:
                st.skip("raw_without_full_bias", len(group))
                continue
            clock = GnssClock.model_validate({k: v for k, v in cvals.items() if v is not None})
        except (ValueError, ValidationError):
            st.skip("raw_bad_clock", len(group))
            continue
        meas: list[GnssMeasurement] = []
        for d in group:
            try:
                mv = {k: _raw_value(k, d[k], _MEAS_INT) for k in _MEAS_FIELDS if k in d}
                meas.append(GnssMeasurement.model_validate({k: v for k, v in mv.items() if v is not None}))
            except (ValueError, ValidationError):
                st.skip("raw_bad_measurement")
        if meas:
            out.append(RawEpoch(clock=clock, measurements=meas))
    return out


def _raw_path(raw: list[RawEpoch], nav: Nav, fixes: list[tuple[int, int, InitialFix]], st: ReadStats,
              src: str) -> list[Epoch]:
    """Epochs from the Raw epochs and navigation data; the platform fix nearest each is the fallback."""
    from shadowmatch.core.obs.rawgnss import raw_epochs_to_epochs

    fb = []
    for e in raw:
        t_ms = int(e.clock.utc().timestamp() * 1000.0)
        fb.append(_nearest_fix(fixes, t_ms))
    rst = ReadStats()
    out = raw_epochs_to_epochs(raw, nav, stats=rst, source=src, fallback_fixes=fb, keep_empty=False)
    for k, v in rst.skipped.items():
        st.skip(k, v)
    st.epochs += len(out)
    return out


def _add_raw_pseudoranges(groups: dict[int, dict[tuple[Constellation, int, str | None], SatelliteObs]],
                          raw: list[RawEpoch]) -> None:
    """Give each Status satellite the pseudorange of the same signal in the Raw epoch within
    :data:`RAW_MAX_DT_S` of its epoch (in place)."""
    if not raw:
        return
    times = [e.clock.utc() for e in raw]
    t_ms = [utc_to_gps_millis(t) for t in times]
    prs = raw_pseudoranges(raw)
    for t_status, sats in groups.items():
        g_ms = utc_to_gps_millis(datetime.fromtimestamp(t_status / 1000.0, tz=UTC))
        k = min(range(len(raw)), key=lambda i: abs(t_ms[i] - g_ms))
        if abs(t_ms[k] - g_ms) > RAW_MAX_DT_S * 1000.0:
            continue
        by_signal = {(r.sys, r.prn, r.code[1:2]): r.pr_m for r in prs[k] if r.reason is None}
        for key, sat in sats.items():
            band = (sat.signal or "1")[:1]
            pr = by_signal.get((sat.constellation.value, sat.prn, band))
            if pr is not None:
                sats[key] = sat.model_copy(update={"pseudorange_m": pr})


def read_android_raw_epochs(path: str | Path, *, stats: ReadStats | None = None) -> list[RawEpoch]:
    """The Raw lines of a GnssLogger log as :class:`~shadowmatch.core.obs.rawgnss.RawEpoch` objects, in file
    order (lines that do not validate are skipped and counted in ``stats``)."""
    st = stats if stats is not None else ReadStats()
    rows = []
    for kind, d, _ln in _iter_records(Path(path), st):
        if kind == "Raw":
            rows.append(d)
            st.records += 1
    out = _raw_epochs(rows, st)
    st.epochs += len(out)
    return out


def read_android_raw(path: str | Path, *, stats: ReadStats | None = None) -> list[dict[str, float | None]]:
    """The Raw (GnssMeasurement) records of a GnssLogger log as dicts of numbers (None where empty).

    Keys are GnssLogger's column names (``TimeNanos``, ``FullBiasNanos``, ``ReceivedSvTimeNanos``,
    ``Svid``, ``ConstellationType``, ``Cn0DbHz``, ``State``, …), values as logged (ns, dB-Hz, …).
    """
    p = Path(path)
    st = stats if stats is not None else ReadStats()
    rows: list[dict[str, float | None]] = []
    for kind, d, _ln in _iter_records(p, st):
        if kind != "Raw":
            continue
        try:
            rows.append({k: (None if v in ("", "NaN") else float(v)) for k, v in d.items()
                         if k not in ("CodeType",)})
            st.records += 1
        except ValueError:
            st.skip("bad_field")
    return rows


def android_nmea_lines(path: str | Path) -> list[str]:
    """The NMEA sentences logged as ``NMEA,<sentence>,<millis>`` lines in a GnssLogger log."""
    out = []
    for line in Path(path).read_text(encoding="utf-8", errors="replace").splitlines():
        if line.startswith("NMEA,"):
            out.append(line[5:])
    return out


def looks_like_android(head: bytes) -> bool:
    """True when the first bytes of a file look like a GnssLogger text log."""
    text = head.decode("utf-8", errors="replace")
    if "GnssLogger" in text or "# Header Description" in text:
        return True
    kinds = [ln.split(",", 1)[0].lstrip("# ") for ln in text.splitlines()[:200]]
    return sum(k in ("Raw", "Fix", "Status") for k in kinds) >= 2
