"""Broadcast navigation data: RINEX 2.11 / 3.x navigation files → :class:`Nav` tables, and the text reading
every RINEX reader shares (gzip, Unix compress and Hatanaka recognised from content), and
:func:`rinex_file_type`, which tells observation from navigation files by their first line.

Part of the core because the server and the client compute satellite positions from broadcast
ephemerides for phones' raw measurements (``docs/architecture.md`` §GNSS in the core); the RINEX
*observation* reader is :mod:`shadowmatch.core.gnss.rinexobs`. Our own column reader, not georinex, for two
measured reasons (``docs/gnss.md``): speed, and georinex 1.16.2 returns no values for the HKSC BeiDou
navigation file ``hksc155c.20b``.

Times are GPS seconds since 1980-01-06 (``t_gps_s``, float64).
"""

from __future__ import annotations

import gzip
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from shadowmatch.core.arrays import F64
from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.observations import (
    GPS_EPOCH,
    SECONDS_PER_WEEK,
    gps_millis_to_utc,
    utc_to_gps_millis,
)

__all__ = [
    "BDT_MINUS_GPST_S",
    "BDT_WEEK_OFFSET",
    "KEPLER_FIELDS",
    "SYSTEMS",
    "Nav",
    "decode_text",
    "gps_seconds",
    "header_end",
    "merge_navs",
    "nav_from_text",
    "read_nav",
    "read_text",
    "rinex_file_type",
    "rinex_version",
    "year4",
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


def gps_seconds(y: int, mo: int, d: int, h: int, mi: int, s: float) -> float:
    """GPS-time seconds of a calendar epoch read as GPS time (no leap seconds) [s]."""
    dt = datetime(y, mo, d, h, mi, 0, tzinfo=UTC)
    return (dt - GPS_EPOCH).total_seconds() + s


def year4(yy: int) -> int:
    """A RINEX 2 two-digit year as four digits (80–99 → 19xx, 00–79 → 20xx)."""
    return yy + (2000 if yy < 80 else 1900)


_NAV_TYPES = frozenset("NGHLBCEJQIM")
"""RINEX 2 navigation file types (GPS N, GLONASS G, SBAS H, Galileo L/E, BeiDou B/C, QZSS J/Q, NavIC I, mixed M
in RINEX 3)."""


def rinex_file_type(head: bytes) -> str | None:
    """What a RINEX file is, from its first bytes (decompressed): ``'obs'`` (observation, Hatanaka included),
    ``'nav'`` (navigation), ``'other'`` (meteorological, clock, …) or None when it is not RINEX at all. Blank
    lines before the header are tolerated."""
    first = next((ln for ln in head.split(b"\n") if ln.strip()), b"")
    if b"CRINEX VERS" in first:
        return "obs"
    if b"RINEX VERSION / TYPE" not in first:
        return None
    kind = first[20:21].upper()
    if kind == b"O":
        return "obs"
    if b"METEOROLOGICAL" in first.upper():
        return "other"
    if kind.decode("latin-1") in _NAV_TYPES or b"NAV" in first.upper():
        return "nav"
    return "other"


def rinex_version(lines: list[str], p: Path) -> float:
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
    return decode_text(raw, str(p))


def decode_text(raw: bytes, name: str) -> list[str]:
    """The lines of RINEX file content ``raw`` (gzip, Unix compress — with ``unlzw3`` — and Hatanaka — with
    ``hatanaka`` — decompressed from content); ``name`` is for messages."""
    try:
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        elif raw[:2] == b"\x1f\x9d":
            try:
                import unlzw3
            except ImportError:
                raise ObservationError(f"{name}: Unix-compress (.Z) file: install unlzw3 to read it") from None
            raw = bytes(unlzw3.unlzw(raw))
    except ObservationError:
        raise
    except Exception as exc:
        raise ObservationError(f"{name}: compressed file that cannot be decompressed: {exc}") from exc
    if b"CRINEX VERS" in raw[:80]:
        try:
            import hatanaka
        except ImportError:
            raise ObservationError(f"{name}: Hatanaka-compressed RINEX: install hatanaka to read it") from None
        try:
            raw = hatanaka.decompress(raw)
        except Exception as exc:
            raise ObservationError(f"{name}: Hatanaka-compressed RINEX that cannot be decompressed: {exc}") from exc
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



def header_end(lines: list[str], p: Path | str) -> int:
    """Index of the first line after ``END OF HEADER``; :class:`ObservationError` when there is none."""
    for i, ln in enumerate(lines):
        if ln[60:73] == "END OF HEADER":
            return i + 1
    raise ObservationError(f"{p}: RINEX header has no END OF HEADER line")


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
        """The RINEX letters of the systems with at least one record."""
        s = {k for k, v in self.kepler.items() if v["prn"].size}
        if self.glonass and self.glonass["prn"].size:
            s.add("R")
        return s

    def toe_span_gps_s(self) -> tuple[float, float] | None:
        """(earliest, latest) time of ephemeris over every record [GPS s], or None without records."""
        toes = [t["toe"] for t in [*self.kepler.values(), self.glonass] if t and t["toe"].size]
        if not toes:
            return None
        allt = np.concatenate(toes)
        return float(allt.min()), float(allt.max())

    def span_text(self) -> str:
        """``'GPS, BeiDou ephemerides from 2019-04-28 00:00 to 2019-04-28 23:59 UTC'`` (for messages)."""
        span = self.toe_span_gps_s()
        if span is None:
            return "no ephemerides"
        names = {"G": "GPS", "R": "GLONASS", "E": "Galileo", "C": "BeiDou", "J": "QZSS"}
        systems = ", ".join(names[s] for s in "GRECJ" if s in self.systems())
        f = "%Y-%m-%d %H:%M"
        return (f"{systems} ephemerides from {gps_millis_to_utc(span[0] * 1000.0):{f}} to "
                f"{gps_millis_to_utc(span[1] * 1000.0):{f}} UTC")


def _nav_floats(text: str, n: int) -> list[float]:
    out = []
    for j in range(n):
        s = text[19 * j : 19 * j + 19].strip().replace("D", "E").replace("d", "e")
        out.append(float(s) if s else math.nan)
    return out


def read_nav(paths: str | Path | Sequence[str | Path]) -> Nav:
    """Read RINEX 2/3 navigation files (GPS, GLONASS, Galileo, BeiDou, QZSS, mixed) into one :class:`Nav`.

    Duplicate records (same satellite, same toe and data source) are dropped. Unreadable records are
    skipped; files with no usable record at all raise :class:`ObservationError`.
    """
    plist = [paths] if isinstance(paths, str | Path) else list(paths)
    return _nav_from_lines([(Path(p).name, str(p), read_text(p)) for p in plist])


def nav_from_text(text: str | bytes, name: str = "navigation data") -> Nav:
    """A :class:`Nav` from the content of one RINEX navigation file (text, or bytes that may be gzip or
    Unix-compressed); ``name`` is for messages."""
    raw = text.encode("latin-1", errors="replace") if isinstance(text, str) else bytes(text)
    return _nav_from_lines([(name, name, decode_text(raw, name))])


def merge_navs(navs: Sequence[Nav]) -> Nav:
    """One :class:`Nav` holding every record of ``navs`` (duplicates — same satellite, toe, data source and
    issue — once), sorted by satellite and toe; ionosphere parameters and leap seconds from the first that
    has them."""
    navs = [n for n in navs if n is not None]
    if len(navs) == 1:
        return navs[0]
    out = Nav(sources=[s for n in navs for s in n.sources])
    for s in "GECJ":
        tabs = [n.kepler[s] for n in navs if s in n.kepler and n.kepler[s]["prn"].size]
        if not tabs:
            out.kepler[s] = _kepler_table(s, [])
            continue
        cat = {c: np.concatenate([t[c] for t in tabs]) for c in tabs[0]}
        key = np.stack([cat["prn"], cat["toe"], np.nan_to_num(cat["codes"]), np.nan_to_num(cat["iode"])], axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
        idx = np.sort(first)
        order = idx[np.lexsort((cat["toe"][idx], cat["prn"][idx]))]
        out.kepler[s] = {c: v[order] for c, v in cat.items()}
    gtabs = [n.glonass for n in navs if n.glonass and n.glonass["prn"].size]
    if gtabs:
        cat = {c: np.concatenate([t[c] for t in gtabs]) for c in gtabs[0]}
        _, first = np.unique(np.stack([cat["prn"], cat["toe"]], axis=1), axis=0, return_index=True)
        idx = np.sort(first)
        order = idx[np.lexsort((cat["toe"][idx], cat["prn"][idx]))]
        out.glonass = {c: v[order] for c, v in cat.items()}
    else:
        out.glonass = _glonass_table([])
    out.ion_gps = next((n.ion_gps for n in navs if n.ion_gps is not None), None)
    out.ion_bds = next((n.ion_bds for n in navs if n.ion_bds is not None), None)
    out.leap_s = next((n.leap_s for n in navs if n.leap_s is not None), None)
    return out


def _nav_from_lines(files: list[tuple[str, str, list[str]]]) -> Nav:
    """One :class:`Nav` from (name, where, lines) of navigation files."""
    kep: dict[str, list[list[float]]] = {s: [] for s in "GECJ"}
    glo: list[list[float]] = []
    nav = Nav()
    for name, where, lines in files:
        version = rinex_version(lines, Path(where))
        ftype = lines[0][20:21].upper()
        if ftype == "O" or "METEOROLOGICAL" in lines[0]:
            raise ObservationError(f"{where} line 1: not a navigation file")
        default_sys = {"N": "G", "G": "R", "E": "E", "L": "E", "J": "J", "C": "C", "H": "S"}.get(ftype, "G")
        if version >= 3:
            default_sys = lines[0][40:41] if lines[0][40:41] in SYSTEMS else default_sys
        h_end = header_end(lines, where)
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
        nav.sources.append(name)
        _parse_nav_body(lines, h_end, version, default_sys, kep, glo, nav.leap_s)
    for s, rows in kep.items():
        nav.kepler[s] = _kepler_table(s, rows)
    nav.glonass = _glonass_table(glo)
    if not nav.systems():
        raise ObservationError(
            f"{', '.join(w for _, w, _ in files)}: no usable ephemeris record (read: GPS, GLONASS, Galileo, "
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
                t = gps_seconds(int(rec[0][4:8]), int(rec[0][9:11]), int(rec[0][12:14]), int(rec[0][15:17]),
                           int(rec[0][18:20]), float(rec[0][21:23]))
                vals = _nav_floats(rec[0][23:], 3)
            else:
                prn = int(rec[0][0:2])
                t = gps_seconds(year4(int(rec[0][3:5])), int(rec[0][6:8]), int(rec[0][9:11]),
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
