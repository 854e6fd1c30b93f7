"""RINEX 2.11 / 3.x observation files → :class:`~shadowmatch.core.gnss.obstable.ObsTable`.

Our own column reader, not georinex, for two measured reasons (``docs/gnss.md``): georinex 1.16.2 takes
38 s for the 986-epoch TST observation file (this reader: about 0.3 s) and returns no values for the HKSC
BeiDou navigation file ``hksc155c.20b``. georinex stays the independent reference the tests compare the
observation tables against. Compression: gzip (``.gz``), Unix compress (``.Z``, with ``unlzw3``) and Hatanaka
(``.crx``/``.??d``, with ``hatanaka``) are recognised from content (:func:`shadowmatch.core.gnss.navdata.read_text`).
Navigation files are read by :mod:`shadowmatch.core.gnss.navdata`; the observation reader of the registry,
which turns both into epochs, is :mod:`shadowmatch.core.obs.readers.rinex`.

Times are GPS seconds since 1980-01-06 (``t_gps_s``, float64: 0.24 µs resolution, 1 mm of satellite motion).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import gps_seconds as _gps_s
from shadowmatch.core.gnss.navdata import header_end as _header_end
from shadowmatch.core.gnss.navdata import read_text
from shadowmatch.core.gnss.navdata import rinex_version as _rinex_version
from shadowmatch.core.gnss.navdata import year4 as _year4
from shadowmatch.core.gnss.obstable import ObsTable

__all__ = ["read_obs"]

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


def _obs_value(line: str, k: int, start: int) -> float:
    s = line[start + 16 * k : start + 16 * k + 14]
    if not s.strip():
        return math.nan
    try:
        return float(s)
    except ValueError:
        return math.nan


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


