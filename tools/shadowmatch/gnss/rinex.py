"""RINEX 2.11 / 3.x observation and navigation files → numpy tables.

Our own column readers, not georinex, for two measured reasons (``docs/gnss.md``): georinex 1.16.2 takes
38 s for the 986-epoch TST observation file (this reader: about 0.3 s) and returns no values for the HKSC
BeiDou navigation file ``hksc155c.20b``. georinex stays the independent reference the tests compare the
observation tables against. Compression: gzip (``.gz``), Unix compress (``.Z``, via ``unlzw3``) and Hatanaka
(``.crx``/``.??d``, via ``hatanaka``) are recognised from content.

Times are GPS seconds since 1980-01-06 (``t_gps_s``, float64: 0.24 µs resolution, 1 mm of satellite motion).
"""

from __future__ import annotations

import gzip
import math
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from shadowmatch.core.arrays import F64, I64
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.observations import GPS_EPOCH, SECONDS_PER_WEEK, utc_to_gps_millis

__all__ = [
    "KEPLER_FIELDS",
    "Nav",
    "ObsTable",
    "read_nav",
    "read_obs",
    "read_text",
]


BDT_MINUS_GPST_S = -14.0
"""BeiDou time minus GPS time [s] (BDT started 2006-01-01 00:00:00 UTC, 14 leap seconds after GPST)."""
BDT_WEEK_OFFSET = 1356
"""GPS week number of BDT week 0."""

KEPLER_FIELDS: tuple[str, ...] = (
    "af0", "af1", "af2", "iode", "crs", "dn", "m0", "cuc", "e", "cus", "sqrta", "toe_sow", "cic", "omg0",
    "cis", "i0", "crc", "omg", "omgd", "idot", "codes", "week", "l2p", "sva", "svh", "tgd", "tgd2", "ttr", "fit",
)
"""Columns of a Keplerian record (GPS, Galileo, BeiDou, QZSS), in RINEX order; ``tgd`` is GPS/QZSS TGD,
Galileo BGD E5a/E1 or BeiDou TGD1 (B1/B3) [s]; ``codes`` is Galileo's data-source bit field."""

SYSTEMS = "GRECJSI"


def _gps_s(y: int, mo: int, d: int, h: int, mi: int, s: float) -> float:
    """GPS-time seconds of a calendar epoch read as GPS time (no leap seconds) [s]."""
    dt = datetime(y, mo, d, h, mi, 0, tzinfo=UTC)
    return (dt - GPS_EPOCH).total_seconds() + s


def _year4(yy: int) -> int:
    """A RINEX 2 two-digit year as four digits (80–99 → 19xx, 00–79 → 20xx)."""
    return yy + (2000 if yy < 80 else 1900)


def _rinex_version(lines: list[str], p: Path) -> float:
    """The RINEX version of a file's first line; :class:`ObservationError` if it is not a RINEX file."""
    if not lines or "RINEX VERSION / TYPE" not in lines[0]:
        raise ObservationError(f"{p} line 1: not a RINEX file (no 'RINEX VERSION / TYPE' label)")
    try:
        return float(lines[0][:9])
    except ValueError as exc:
        raise ObservationError(f"{p} line 1: unreadable RINEX version {lines[0][:9]!r}") from exc


def read_text(path: str | Path) -> list[str]:
    """The lines of a RINEX file, decompressing gzip, Unix compress and Hatanaka from content."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise ObservationError(f"{p}: cannot read: {exc}") from exc
    try:
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        elif raw[:2] == b"\x1f\x9d":
            import unlzw3

            raw = bytes(unlzw3.unlzw(raw))
    except Exception as exc:
        raise ObservationError(f"{p}: compressed file that cannot be decompressed: {exc}") from exc
    if b"CRINEX VERS" in raw[:80]:
        try:
            import hatanaka

            raw = hatanaka.decompress(raw)
        except Exception as exc:
            raise ObservationError(f"{p}: Hatanaka-compressed RINEX that cannot be decompressed: {exc}") from exc
    lines = _undouble(raw.decode("latin-1").splitlines())
    k = 0
    while k < len(lines) and not lines[k].strip():
        k += 1  # blank lines before the header (padding) are dropped
    return lines[k:]


def _undouble(lines: list[str]) -> list[str]:
    """The lines of a double-spaced file (a blank line after every line: CRLF files sent through a text
    mode transfer end lines with ``\\r\\r\\n``) without the inserted blank lines; other files unchanged.

    RINEX has no blank header lines and at most a few blank observation lines, so a file whose every
    second line is blank is recognised safely."""
    odd = lines[1::2]
    if len(odd) >= 10 and sum(1 for ln in odd if not ln.strip()) >= 0.99 * len(odd):
        return lines[0::2]
    return lines


# ------------------------------------------------------------------------------------------------------
# Observations
# ------------------------------------------------------------------------------------------------------

_CODE_PRIORITY_V3: dict[str, tuple[str, ...]] = {
    "G": ("C1C", "C1W", "C1P", "C1X", "C1L", "C1S"),
    "R": ("C1C", "C1P"),
    "E": ("C1C", "C1X", "C1B"),
    "J": ("C1C", "C1X", "C1L", "C1S"),
    "C": ("C2I", "C1I", "C2X", "C2Q"),
    "S": ("C1C",),
    "I": ("C5A",),
}
_CODE_PRIORITY_V2: dict[str, tuple[str, ...]] = {
    "G": ("C1", "P1"), "R": ("C1", "P1"), "E": ("C1",), "J": ("C1",), "C": ("C2", "C1"), "S": ("C1",), "I": ("C5",),
}


@dataclass
class ObsTable:
    """Pseudoranges and C/N0 of one signal per satellite (the L1/E1/B1I-band civil code), one row each.

    ``t_gps_s`` (n_epochs,) epoch times [GPS s]; rows: ``epoch`` (n,) int64 index into ``t_gps_s``,
    ``sys`` (n,) '<U1' RINEX system letter, ``prn`` (n,) int64, ``pr_m`` (n,) pseudorange [m] (NaN if none),
    ``cn0_dbhz`` (n,) [dB-Hz] (NaN if none), ``doppler_hz`` (n,) Doppler of the same signal [Hz] (NaN if
    none; positive when the satellite approaches), ``code`` (n,) '<U3' observation code used (e.g. 'C1C').
    ``approx_ecef_m``: header APPROX POSITION XYZ [m] or None. ``skipped``: what the reader skipped, by
    reason (``bad_line``, ``sat_count_mismatch``, ``duplicate_satellite``, ``bad_satellite_line``,
    ``bad_epoch_time``, ``duplicate_epoch``, ``misaligned_record``, …), ``n_skipped`` their total.
    """

    t_gps_s: F64
    epoch: I64
    sys: NDArray[np.str_]
    prn: I64
    pr_m: F64
    cn0_dbhz: F64
    code: NDArray[np.str_]
    approx_ecef_m: F64 | None = None
    doppler_hz: F64 | None = None
    version: float = 3.0
    source: str = ""
    n_skipped: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    """Skipped lines or epoch records by reason (``n_skipped`` is their sum)."""

    @property
    def n_epochs(self) -> int:
        return int(self.t_gps_s.size)

    def epoch_slices(self) -> list[slice]:
        """Row ranges of each epoch (rows are sorted by epoch)."""
        b = np.searchsorted(self.epoch, np.arange(self.n_epochs + 1))
        return [slice(int(b[i]), int(b[i + 1])) for i in range(self.n_epochs)]


def _obs_value(line: str, k: int, start: int) -> float:
    s = line[start + 16 * k : start + 16 * k + 14]
    if not s.strip():
        return math.nan
    try:
        return float(s)
    except ValueError:
        return math.nan


def _header_end(lines: list[str], p: Path) -> int:
    for i, ln in enumerate(lines):
        if ln[60:73] == "END OF HEADER":
            return i + 1
    raise ObservationError(f"{p}: RINEX header has no END OF HEADER line")


def read_obs(path: str | Path) -> ObsTable:
    """Read a RINEX 2.11 or 3.x observation file (plain, gzip or Hatanaka).

    Keeps per satellite the first available code of the L1/E1/B1I band (``C1C`` > ``C1W`` … for GPS; ``C2I``
    or RINEX 3.02's ``C1I`` for BeiDou) and the S observable of the same signal. Epochs with flag > 1
    (events) are skipped; a malformed satellite line is skipped and counted in ``n_skipped``.
    """
    p = Path(path)
    lines = read_text(p)
    version = _rinex_version(lines, p)
    if lines[0][20:21].upper() != "O":
        raise ObservationError(f"{p} line 1: not an observation file (type {lines[0][20:21]!r})")
    h_end = _header_end(lines, p)
    approx: F64 | None = None
    types_v3: dict[str, list[str]] = {}
    types_v2: list[str] = []
    cur_sys = ""
    for ln in lines[: h_end - 1]:
        label = ln[60:].strip()
        if label == "APPROX POSITION XYZ":
            try:
                a = np.array([float(ln[0:14]), float(ln[14:28]), float(ln[28:42])])
                approx = a if np.linalg.norm(a) > 6.0e6 else None
            except ValueError:
                approx = None
        elif label == "SYS / # / OBS TYPES":
            if ln[0] != " ":
                cur_sys = ln[0]
                types_v3[cur_sys] = []
            types_v3.setdefault(cur_sys, []).extend(ln[7:58].split())
        elif label == "# / TYPES OF OBSERV":
            types_v2.extend(ln[6:60].split())
    if version >= 3:
        return _read_obs_v3(p, lines, h_end, types_v3, approx, version)
    return _read_obs_v2(p, lines, h_end, types_v2, approx, version)


class _ObsRows:
    """Observation rows as they are read, then the :class:`ObsTable` (the part both RINEX readers share)."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.ep: list[int] = []
        self.sy: list[str] = []
        self.pr: list[int] = []
        self.rng: list[float] = []
        self.cn: list[float] = []
        self.dop: list[float] = []
        self.cd: list[str] = []
        self.skipped: dict[str, int] = {}
        self._seen_t: set[float] = set()

    def skip(self, reason: str, n: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + n

    def new_epoch(self, t: float) -> int | None:
        """Index of a new epoch at ``t`` [GPS s], or None (counted) when an epoch at that time exists."""
        key = round(t, 6)
        if key in self._seen_t:
            self.skip("duplicate_epoch")
            return None
        self._seen_t.add(key)
        self.times.append(t)
        return len(self.times) - 1

    def add(self, k: int, s: str, prn: int, pr_m: float, cn0_dbhz: float, code: str,
            doppler_hz: float = math.nan) -> None:
        self.ep.append(k)
        self.sy.append(s)
        self.pr.append(prn)
        self.rng.append(pr_m)
        self.cn.append(cn0_dbhz)
        self.dop.append(doppler_hz)
        self.cd.append(code)

    def table(self, p: Path, approx: F64 | None, version: float, no_epoch: str) -> ObsTable:
        why = "; skipped: " + ", ".join(f"{k} {v}" for k, v in sorted(self.skipped.items())) if self.skipped else ""
        if not self.times:
            raise ObservationError(f"{p}: {no_epoch}{why}")
        if not self.ep:
            raise ObservationError(
                f"{p}: {len(self.times)} epochs but no observation of a supported signal (an L1/E1/B1I-band code "
                f"or its C/N0 per the header's observation types){why}"
            )
        return ObsTable(
            t_gps_s=np.array(self.times), epoch=np.array(self.ep, dtype=np.int64), sys=np.array(self.sy, dtype="<U1"),
            prn=np.array(self.pr, dtype=np.int64), pr_m=np.array(self.rng), cn0_dbhz=np.array(self.cn),
            code=np.array(self.cd, dtype="<U3"), approx_ecef_m=approx, version=version, source=p.name,
            n_skipped=sum(self.skipped.values()), skipped=dict(self.skipped), doppler_hz=np.array(self.dop),
        )


def _choose(types: list[str], prio: tuple[str, ...]) -> tuple[int, int, int, str] | None:
    """(index of the code, of its S (C/N0) and of its D (Doppler) observable or −1, the code) of the first
    code of ``prio`` present in ``types``."""
    for c in prio:
        if c in types:
            s = "S" + c[1:]
            d = "D" + c[1:]
            return types.index(c), (types.index(s) if s in types else -1), (types.index(d) if d in types else -1), c
    return None


_SAT_LINE_V3 = re.compile(r"[GRECJSI][ 0-9][0-9]")


def _read_obs_v3(p: Path, lines: list[str], start: int, types: dict[str, list[str]], approx: F64 | None,
                 version: float) -> ObsTable:
    """RINEX 3 observation records. An epoch record is its ``>`` line and the satellite lines up to the next
    ``>`` line (blank lines ignored); it is used only when it holds exactly the epoch line's number of
    satellites, each once, each line starting with a system letter and a PRN. Anything else (a corrupted
    count would otherwise pull in the next epoch's lines, and with them duplicate PRNs and pseudoranges of
    another instant) skips that record, counted by reason, and reading resumes at the next ``>`` line."""
    chosen = {s: _choose(t, _CODE_PRIORITY_V3.get(s, ())) for s, t in types.items()}
    out = _ObsRows()
    i = start
    n = len(lines)
    while i < n:
        ln = lines[i]
        i += 1
        if not ln.startswith(">"):
            if ln.strip():
                out.skip("bad_line")
            continue
        j = i
        while j < n and not lines[j].startswith(">"):
            j += 1
        body = [sl for sl in lines[i:j] if sl.strip()]
        i = j
        try:
            flag = int(ln[31:32] or 0)
            nsat = int(ln[32:35])
        except ValueError:
            out.skip("bad_epoch_line", 1 + len(body))
            continue
        if flag > 1:
            continue  # event records: special lines, up to the next epoch
        if len(body) != nsat:
            out.skip("sat_count_mismatch", 1 + len(body))
            continue
        if not all(_SAT_LINE_V3.match(sl) for sl in body):
            out.skip("bad_satellite_line", 1 + len(body))
            continue
        if len({sl[:3] for sl in body}) != len(body):
            out.skip("duplicate_satellite", 1 + len(body))
            continue
        try:
            t = _gps_s(int(ln[2:6]), int(ln[7:9]), int(ln[10:12]), int(ln[13:15]), int(ln[16:18]), float(ln[18:29]))
        except (ValueError, OverflowError):
            out.skip("bad_epoch_time", 1 + len(body))
            continue
        k = out.new_epoch(t)
        if k is None:
            continue
        for sl in body:
            s = sl[0:1]
            c = chosen.get(s)
            if c is None:
                continue
            prn = int(sl[1:3])
            ic, isn, idop, code = c
            v = _obs_value(sl, ic, 3)
            snr = _obs_value(sl, isn, 3) if isn >= 0 else math.nan
            if math.isnan(v) and math.isnan(snr):
                continue
            dop = _obs_value(sl, idop, 3) if idop >= 0 else math.nan
            out.add(k, s, prn, v, snr, "C2I" if (s == "C" and code == "C1I" and version < 3.03) else code, dop)
    return out.table(p, approx, version, "RINEX observation file without any epoch ('>' record)")


_EPOCH_LINE_V2 = re.compile(r" [ 0-9][0-9] [ 0-9][0-9] [ 0-9][0-9] [ 0-9][0-9] [ 0-9][0-9] [ 0-9]{2}\.[0-9]{7}  [0-6][ 0-9]{3}")
_EVENT_LINE_V2 = re.compile(r" {26}  [2-5][ 0-9]{3}")
"""An event record without an epoch (flags 2–5 may leave the date blank)."""
_SAT_ID_V2 = re.compile(r"[GRECJSI ][ 0-9][0-9]")


def _read_obs_v2(p: Path, lines: list[str], start: int, types: list[str], approx: F64 | None,
                 version: float) -> ObsTable:
    """RINEX 2 observation records. RINEX 2 has no record marker, so a record is checked three ways: its
    epoch line has the fixed layout, it lists exactly its number of satellites (continuation lines blank
    before column 33), and the line after its observation lines is the next epoch line (or the end; blank
    padding lines between records are skipped). A record failing a check is skipped and counted, and
    reading resumes at the next line with the epoch-line layout."""
    if not types:
        raise ObservationError(f"{p}: RINEX 2 header has no '# / TYPES OF OBSERV'")
    chosen = {s: _choose(types, prio) for s, prio in _CODE_PRIORITY_V2.items()}
    nlines_per_sat = (len(types) + 4) // 5
    out = _ObsRows()
    i = start
    n = len(lines)

    def is_epoch(k: int) -> bool:
        return _EPOCH_LINE_V2.match(lines[k]) is not None or _EVENT_LINE_V2.match(lines[k]) is not None

    def resync(k: int) -> int:
        while k < n and not is_epoch(k):
            k += 1
        return k

    while i < n:
        ln = lines[i]
        if not is_epoch(i):
            if ln.strip():
                out.skip("bad_line")
            i += 1
            continue
        flag = int(ln[28:29])
        nsat = int(ln[29:32].strip() or 0)
        i += 1
        if flag > 1:
            i += nsat  # event: that many special records follow
            continue
        sats = [ln[32 + j : 35 + j] for j in range(0, 36, 3)]
        while len(sats) < nsat and i < n and not lines[i][:32].strip() and lines[i][32:].strip():
            sats.extend(lines[i][32 + j : 35 + j] for j in range(0, 36, 3))
            i += 1
        listed = [x for x in sats[:nsat] if x.strip()]
        extra = [x for x in sats[nsat:] if x.strip()]
        end = i + nsat * nlines_per_sat
        nxt = end
        while nxt < n and not lines[nxt].strip():
            nxt += 1
        if len(listed) != nsat or extra or not all(_SAT_ID_V2.fullmatch(x) for x in listed):
            out.skip("sat_count_mismatch")
            i = resync(i)
            continue
        if end > n or (nxt < n and not is_epoch(nxt)):
            out.skip("misaligned_record")
            i = resync(i)
            continue
        if len({("G" if x[0] == " " else x[0]) + x[1:] for x in listed}) != nsat:
            out.skip("duplicate_satellite")
            i = nxt
            continue
        try:
            t = _gps_s(_year4(int(ln[1:3])), int(ln[4:6]), int(ln[7:9]), int(ln[10:12]),
                       int(ln[13:15]), float(ln[15:26]))
        except (ValueError, OverflowError):
            out.skip("bad_epoch_time")
            i = nxt
            continue
        k = out.new_epoch(t)
        if k is None:
            i = nxt
            continue
        for sid in listed:
            block = lines[i : i + nlines_per_sat]
            i += nlines_per_sat
            s = sid[0] if sid[0] != " " else "G"
            c = chosen.get(s)
            if c is None:
                continue
            prn = int(sid[1:3])
            ic, isn, idop, code = c

            def val(idx: int, block: list[str] = block) -> float:
                if idx < 0 or idx // 5 >= len(block):
                    return math.nan
                return _obs_value(block[idx // 5], idx % 5, 0)

            v, snr = val(ic), val(isn)
            if math.isnan(v) and math.isnan(snr):
                continue
            out.add(k, s, prn, v, snr, code, val(idop))
        i = nxt
    return out.table(p, approx, version, "RINEX 2 observation file without any epoch")


# ------------------------------------------------------------------------------------------------------
# Navigation
# ------------------------------------------------------------------------------------------------------

@dataclass
class Nav:
    """Broadcast ephemerides and ionosphere parameters.

    ``kepler[sys]``: dict of column → (m,) float64 arrays (:data:`KEPLER_FIELDS` plus ``prn``, ``toc`` and
    ``toe`` as GPS seconds [s]) for systems G, E, C, J. ``glonass``: dict with ``prn``, ``toe`` [GPS s],
    ``taun`` (= −TauN from RINEX, [s]), ``gamn`` [-], ``pos_m``/``vel_mps``/``acc_mps2`` (m, 3), ``health``,
    ``freq_num``. ``ion_gps``: Klobuchar α0..α3, β0..β3 or None.
    """

    kepler: dict[str, dict[str, F64]] = field(default_factory=dict)
    glonass: dict[str, F64] = field(default_factory=dict)
    ion_gps: F64 | None = None
    ion_bds: F64 | None = None
    leap_s: int | None = None
    sources: list[str] = field(default_factory=list)

    def systems(self) -> set[str]:
        s = {k for k, v in self.kepler.items() if v["prn"].size}
        if self.glonass and self.glonass["prn"].size:
            s.add("R")
        return s


def _nav_floats(text: str, n: int) -> list[float]:
    out = []
    for j in range(n):
        s = text[19 * j : 19 * j + 19].strip().replace("D", "E").replace("d", "e")
        out.append(float(s) if s else math.nan)
    return out


def read_nav(paths: str | Path | list[str | Path] | tuple[str | Path, ...]) -> Nav:
    """Read RINEX 2/3 navigation files (GPS, GLONASS, Galileo, BeiDou, QZSS, mixed) into one :class:`Nav`.

    Duplicate records (same satellite, same toe and data source) are dropped. Unreadable records are
    skipped; a file with no usable record raises :class:`ObservationError`.
    """
    plist = [paths] if isinstance(paths, str | Path) else list(paths)
    kep: dict[str, list[list[float]]] = {s: [] for s in "GECJ"}
    glo: list[list[float]] = []
    nav = Nav()
    for path in plist:
        p = Path(path)
        lines = read_text(p)
        version = _rinex_version(lines, p)
        ftype = lines[0][20:21].upper()
        if ftype == "O" or "METEOROLOGICAL" in lines[0]:
            raise ObservationError(f"{p} line 1: not a navigation file")
        default_sys = {"N": "G", "G": "R", "E": "E", "L": "E", "J": "J", "C": "C", "H": "S"}.get(ftype, "G")
        if version >= 3:
            default_sys = lines[0][40:41] if lines[0][40:41] in SYSTEMS else default_sys
        h_end = _header_end(lines, p)
        for ln in lines[: h_end - 1]:
            label = ln[60:].strip()
            try:
                if label == "IONOSPHERIC CORR":
                    vals = [float(ln[5 + 12 * j : 17 + 12 * j].replace("D", "E")) for j in range(4)]
                    if ln.startswith("GPSA"):
                        nav.ion_gps = np.array(vals + list(nav.ion_gps[4:] if nav.ion_gps is not None else [0] * 4))
                    elif ln.startswith("GPSB"):
                        a = list(nav.ion_gps[:4]) if nav.ion_gps is not None else [0.0] * 4
                        nav.ion_gps = np.array(a + vals)
                    elif ln.startswith("BDSA"):
                        nav.ion_bds = np.array(vals + [0.0] * 4)
                    elif ln.startswith("BDSB") and nav.ion_bds is not None:
                        nav.ion_bds[4:] = vals
                elif label in ("ION ALPHA", "ION BETA"):
                    vals = [float(ln[2 + 12 * j : 14 + 12 * j].replace("D", "E")) for j in range(4)]
                    cur = nav.ion_gps if nav.ion_gps is not None else np.zeros(8)
                    if label == "ION ALPHA":
                        cur[:4] = vals
                    else:
                        cur[4:] = vals
                    nav.ion_gps = cur
                elif label == "LEAP SECONDS":
                    nav.leap_s = int(ln[0:6])
            except ValueError:
                pass
        nav.sources.append(p.name)
        _parse_nav_body(lines, h_end, version, default_sys, kep, glo, nav.leap_s)
    for s, rows in kep.items():
        nav.kepler[s] = _kepler_table(s, rows)
    nav.glonass = _glonass_table(glo)
    if not nav.systems():
        raise ObservationError(
            f"{', '.join(str(x) for x in plist)}: no usable ephemeris record (read: GPS, GLONASS, Galileo, "
            "BeiDou and QZSS broadcast records; SBAS and NavIC navigation records are not used)"
        )
    return nav


def _parse_nav_body(lines: list[str], start: int, version: float, default_sys: str,
                    kep: dict[str, list[list[float]]], glo: list[list[float]], leap: int | None) -> None:
    v3 = version >= 3
    off = 4 if v3 else 3
    i = start
    n = len(lines)
    while i < n:
        ln = lines[i]
        if not ln.strip():
            i += 1
            continue
        s = ln[0] if v3 else default_sys
        if s not in SYSTEMS:
            i += 1
            continue
        nlines = 4 if s in "RS" else 8
        rec = lines[i : i + nlines]
        i += nlines
        try:
            if v3:
                prn = int(rec[0][1:3])
                t = _gps_s(int(rec[0][4:8]), int(rec[0][9:11]), int(rec[0][12:14]), int(rec[0][15:17]),
                           int(rec[0][18:20]), float(rec[0][21:23]))
                vals = _nav_floats(rec[0][23:], 3)
            else:
                prn = int(rec[0][0:2])
                t = _gps_s(_year4(int(rec[0][3:5])), int(rec[0][6:8]), int(rec[0][9:11]),
                           int(rec[0][12:14]), int(rec[0][15:17]), float(rec[0][17:22]))
                vals = _nav_floats(rec[0][22:], 3)
            for r in rec[1:]:
                vals.extend(_nav_floats(r[off:], 4))
        except (ValueError, IndexError):
            continue
        if s in "GECJ":
            if s == "C":
                t -= BDT_MINUS_GPST_S  # toc in BDT → GPST
            kep[s].append([float(prn), t, *vals[:29]])
        elif s == "R":
            # toc is UTC(SU): GPST = UTC + leap seconds
            if leap is None:
                dt = GPS_EPOCH + timedelta(seconds=t)
                leap_s = utc_to_gps_millis(dt) / 1000.0 - t
            else:
                leap_s = float(leap)
            glo.append([float(prn), t + leap_s, *vals[:15]])


def _kepler_table(s: str, rows: list[list[float]]) -> dict[str, F64]:
    cols = ("prn", "toc", *KEPLER_FIELDS)
    if not rows:
        return {c: np.zeros(0) for c in (*cols, "toe")}
    a = np.array([r + [math.nan] * (len(cols) - len(r)) for r in rows], dtype=np.float64)
    d = {c: a[:, j] for j, c in enumerate(cols)}
    # Absolute toe [GPS s]: the toe seconds-of-week nearest toc (immune to week-number conventions).
    toc_sow_sys = np.mod(d["toc"] + (BDT_MINUS_GPST_S if s == "C" else 0.0), SECONDS_PER_WEEK)
    dsow = d["toe_sow"] - toc_sow_sys
    dsow = dsow - SECONDS_PER_WEEK * np.round(dsow / SECONDS_PER_WEEK)
    d["toe"] = d["toc"] + dsow
    ok = np.isfinite(d["sqrta"]) & (d["sqrta"] > 1000.0) & np.isfinite(d["toe"])
    # Drop exact duplicates (same sat, toe, data source, IODE).
    key = np.stack([d["prn"], d["toe"], np.nan_to_num(d["codes"]), np.nan_to_num(d["iode"])], axis=1)
    _, first = np.unique(key[ok], axis=0, return_index=True)
    idx = np.flatnonzero(ok)[np.sort(first)]
    order = idx[np.lexsort((d["toe"][idx], d["prn"][idx]))]
    return {c: v[order] for c, v in d.items()}


def _glonass_table(rows: list[list[float]]) -> dict[str, F64]:
    if not rows:
        return {"prn": np.zeros(0), "toe": np.zeros(0)}
    a = np.array([r + [math.nan] * (17 - len(r)) for r in rows], dtype=np.float64)
    # vals: -TauN, GammaN, tk, X, Xd, Xa, health, Y, Yd, Ya, freq, Z, Zd, Za, age
    key = np.stack([a[:, 0], a[:, 1]], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    a = a[np.sort(first)]
    a = a[np.lexsort((a[:, 1], a[:, 0]))]
    v = a[:, 2:]
    return {
        "prn": a[:, 0], "toe": a[:, 1], "taun": v[:, 0], "gamn": v[:, 1],
        "pos_m": np.stack([v[:, 3], v[:, 7], v[:, 11]], axis=1) * 1e3,
        "vel_mps": np.stack([v[:, 4], v[:, 8], v[:, 12]], axis=1) * 1e3,
        "acc_mps2": np.stack([v[:, 5], v[:, 9], v[:, 13]], axis=1) * 1e3,
        "health": v[:, 6], "freq_num": v[:, 10],
    }
