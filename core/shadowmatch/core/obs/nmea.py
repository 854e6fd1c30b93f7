"""NMEA 0183 (2.3 to 4.11) reader: GGA, RMC, GNS, GST, ZDA, GLL and GSV sentences → :class:`Epoch` objects.

Every talker is read (``GP``, ``GL``, ``GA``, ``GB``/``BD``, ``GQ``/``QZ``, ``GI``, ``GN``), multi-sentence
GSV groups are merged, NMEA 4.10+ GSV signal ids become RINEX 3 signal codes (``'1C'``, ``'2L'``, ``'7I'``, …;
``None`` when a pre-4.10 receiver does not say), satellites with an empty SNR are kept as *not tracked*.

Epochs: a new epoch starts at each new time of day in a time-bearing sentence (GGA, RMC, GNS, GLL, ZDA, GST);
GSV sentences belong to the epoch of the last time seen (GSV carries no time). The date comes from RMC or
ZDA; epochs before the first date take that date (or the ``date`` argument); a file with no date at all is
rejected unless ``date`` is given. An epoch's fix comes from GGA (else GNS, else RMC): the height is
ellipsoidal (``altitude + geoid separation``); the horizontal accuracy is GST's error ellipse when the
receiver sends GST, else ``HDOP × HDOP_UERE_M``.

Robustness: lines with bad checksums, truncated lines, unknown or proprietary sentences, fields that do not
parse and binary garbage are skipped and counted in a :class:`ReadStats`; nothing raises for a bad line.

Two engines give the same epochs: ``'fast'`` (default: a small tokenizer for the seven sentence types used,
about 10 µs a sentence) and ``'pynmeagps'`` (the maintained general parser, about 80 µs a sentence: too slow
for an hour of 1 Hz multi-constellation data in 2 s, so it is the reference the tests check ``'fast'``
against). Android GnssLogger ``NMEA,<sentence>,<millis>`` lines are accepted by both.
"""

from __future__ import annotations

import functools
import math
import operator
import re
from collections.abc import Iterable
from datetime import UTC, date, datetime, time, timedelta
from pathlib import Path
from typing import Any, Literal

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, ReadStats, SatelliteObs

__all__ = [
    "HDOP_UERE_M",
    "NMEA_SIGNALS",
    "looks_like_nmea",
    "nmea_sat",
    "parse_nmea_lines",
    "read_nmea",
]

HDOP_UERE_M = 5.0
"""User equivalent range error used to turn HDOP into a 1-σ horizontal accuracy when there is no GST [m]."""

_C = Constellation

_TALKERS: dict[str, Constellation | None] = {
    "GP": _C.GPS, "GL": _C.GLONASS, "GA": _C.GALILEO, "GB": _C.BEIDOU, "BD": _C.BEIDOU,
    "GQ": _C.QZSS, "QZ": _C.QZSS, "GI": _C.NAVIC, "IN": _C.NAVIC, "GN": None,
}

NMEA_SIGNALS: dict[Constellation, dict[int, str]] = {
    _C.GPS: {1: "1C", 2: "1P", 3: "1M", 4: "2P", 5: "2S", 6: "2L", 7: "5I", 8: "5Q", 9: "1L", 10: "1S"},
    _C.GLONASS: {1: "1C", 2: "1P", 3: "2C", 4: "2P"},
    _C.GALILEO: {1: "5Q", 2: "7Q", 3: "8Q", 4: "6A", 5: "6C", 6: "1A", 7: "1C"},
    _C.BEIDOU: {1: "2I", 2: "2Q", 3: "1D", 4: "1A", 5: "5D", 6: "7D", 7: "8D", 8: "6I", 9: "6Q", 10: "6A",
                11: "7I", 12: "7Q"},
    _C.QZSS: {1: "1C", 2: "1S", 3: "1L", 4: "1E", 5: "2S", 6: "2L", 7: "5I", 8: "5Q", 9: "6S", 10: "6E"},
    _C.NAVIC: {1: "5A"},
    _C.SBAS: {1: "1C", 7: "5I"},
}
"""NMEA 4.11 GSV signal id → RINEX 3 signal code (band and attribute), per constellation."""

_TIME_SENTENCES = frozenset({"GGA", "RMC", "GNS", "GLL", "ZDA", "GST"})
KNOT_MPS = 1852.0 / 3600.0
"""One knot [m/s]."""
RMC_VELOCITY_SIGMA_MPS = 0.5
"""1-σ per horizontal component assumed for RMC speed and course [m/s] (NMEA carries no accuracy)."""
_KNOWN = _TIME_SENTENCES | {"GSV", "GSA", "VTG", "TXT", "GBS", "GRS", "DTM", "THS", "HDT", "VLW"}


def nmea_sat(talker: str, nmea_prn: int) -> tuple[Constellation, int] | None:
    """(constellation, PRN as RINEX numbers it) of a GSV satellite number under a talker, or None.

    Handles the NMEA 2.3–4.0 ranges (GPS 1–32, SBAS 33–64 → PRN 120–151, GLONASS 65–96 → slot 1–32,
    QZSS 193–202, Galileo 301–336, BeiDou 401–463) as well as the 4.10+ per-talker numbering.
    """
    c = _TALKERS.get(talker)
    n = nmea_prn
    if c is _C.GLONASS:
        if 65 <= n <= 96:
            return _C.GLONASS, n - 64
        return (_C.GLONASS, n) if 1 <= n <= 32 else None
    if c is _C.GALILEO:
        if 301 <= n <= 336:
            return _C.GALILEO, n - 300
        return (_C.GALILEO, n) if 1 <= n <= 36 else None
    if c is _C.BEIDOU:
        for off in (400, 200, 100):
            if off < n <= off + 63:
                return _C.BEIDOU, n - off
        return (_C.BEIDOU, n) if 1 <= n <= 63 else None
    if c is _C.QZSS:
        if 193 <= n <= 202:
            return _C.QZSS, n - 192
        return (_C.QZSS, n) if 1 <= n <= 10 else None
    if c is _C.NAVIC:
        return (_C.NAVIC, n) if 1 <= n <= 14 else None
    # GP or GN: the NMEA 2.3–4.0 numbering across systems.
    if 1 <= n <= 32:
        return _C.GPS, n
    if 33 <= n <= 64:
        return _C.SBAS, n + 87
    if 65 <= n <= 96:
        return _C.GLONASS, n - 64
    if 120 <= n <= 158:
        return _C.SBAS, n
    if 193 <= n <= 202:
        return _C.QZSS, n - 192
    if 301 <= n <= 336:
        return _C.GALILEO, n - 300
    if 401 <= n <= 463:
        return _C.BEIDOU, n - 400
    return None


_nmea_sat_cached = functools.lru_cache(maxsize=8192)(nmea_sat)


def _f(s: str) -> float | None:
    return float(s) if s else None


def _tod(s: str) -> float:
    """hhmmss.ss → seconds of day [s]."""
    if len(s) < 6:
        raise ValueError(f"bad time {s!r}")
    return int(s[0:2]) * 3600.0 + int(s[2:4]) * 60.0 + float(s[4:])


def _latlon(v: str, hemi: str, deg_digits: int) -> float | None:
    if not v:
        return None
    d = float(v[:deg_digits]) + float(v[deg_digits:]) / 60.0
    if hemi in ("S", "W"):
        d = -d
    elif hemi not in ("N", "E"):
        raise ValueError(f"bad hemisphere {hemi!r}")
    return d


def _ddmmyy(s: str) -> date:
    y = int(s[4:6])
    return date(2000 + y if y < 80 else 1900 + y, int(s[2:4]), int(s[0:2]))


class _Assembler:
    """Collects typed sentence contents into epochs (shared by both engines)."""

    def __init__(self, source: str, default_date: date | None, stats: ReadStats) -> None:
        self.source = source[:64]
        self.stats = stats
        self.date: date | None = None
        self.default_date = default_date
        self.first_date_tod: float | None = None
        self.tod: float | None = None
        self.prev_tod: float | None = None
        self.sats: dict[tuple[Constellation, int, str | None], SatelliteObs] = {}
        self.gga: tuple[float, float, float | None, float | None] | None = None
        self.rmc: tuple[float, float] | None = None
        self.vel: tuple[float, float, float] | None = None
        self.gst: list[list[float]] | None = None
        self.gst_acc: float | None = None
        # Finished epochs: (date or None, tod, sats, fix, velocity east/north/up)
        self.done: list[tuple[date | None, float, list[SatelliteObs], InitialFix | None,
                              tuple[float, float, float] | None]] = []

    # -- epoch boundaries -------------------------------------------------------------------------
    def at_time(self, tod: float) -> None:
        if self.tod is None or abs(tod - self.tod) > 1e-3:
            self.flush()
            if self.date is not None and self.prev_tod is not None and tod < self.prev_tod - 43200.0:
                self.date = self.date + timedelta(days=1)  # midnight without a new date
            self.tod = tod
            self.prev_tod = tod

    def set_date(self, d: date, tod: float | None) -> None:
        if self.date is None:
            self.first_date_tod = tod
        self.date = d

    def flush(self) -> None:
        if self.tod is None:
            return  # satellites seen before the first time go into the first epoch
        fix = self._fix()
        if self.sats or fix is not None:
            self.done.append((self.date, self.tod, list(self.sats.values()), fix, self.vel))
        self.sats = {}
        self.gga = None
        self.rmc = None
        self.vel = None
        self.gst = None
        self.gst_acc = None

    def _fix(self) -> InitialFix | None:
        lat: float | None
        h: float | None = None
        acc: float | None = None
        if self.gga is not None:
            lat, lon, h, hdop = self.gga
            if hdop is not None and hdop > 0:
                acc = min(hdop * HDOP_UERE_M, 10000.0)
        elif self.rmc is not None:
            lat, lon = self.rmc
        else:
            return None
        if self.gst_acc is not None:
            acc = self.gst_acc
        try:
            return InitialFix(lat_deg=lat, lon_deg=lon, h_m=h, accuracy_m=acc, cov_en_m2=self.gst, source="nmea")
        except ValueError:
            self.stats.skip("bad_field")
            return None

    # -- sentence contents --------------------------------------------------------------------------
    def gsv(self, talker: str, sats: list[tuple[int, float | None, float | None, float | None]],
            signal_id: int | None) -> None:
        for prn_n, el, az, snr in sats:
            cp = _nmea_sat_cached(talker, prn_n)
            if cp is None or el is None or az is None:
                self.stats.skip("sat_without_position")
                continue
            if not (-90.0 <= el <= 90.0 and 0.0 <= az <= 360.0) or (snr is not None and not 0.0 <= snr <= 99.0):
                self.stats.skip("bad_field")
                continue
            c, prn = cp
            sig = NMEA_SIGNALS.get(c, {}).get(signal_id) if signal_id is not None else None
            tracked = snr is not None and snr > 0.0
            cn0 = min(snr, 70.0) if tracked and snr is not None else None
            self.sats[(c, prn, sig)] = _sat(c, prn, sig, 0.0 if az >= 360.0 else az, el, cn0, tracked)

    def set_gga(self, lat: float | None, lon: float | None, quality: int, hdop: float | None,
                alt: float | None, sep: float | None) -> None:
        if quality == 0 or lat is None or lon is None:
            return
        h = None if alt is None else alt + (sep or 0.0)
        self.gga = (lat, lon, h, hdop)

    def set_rmc(self, valid: bool, lat: float | None, lon: float | None, speed_knots: float | None = None,
                course_deg: float | None = None) -> None:
        if valid and lat is not None and lon is not None:
            self.rmc = (lat, lon)
            if speed_knots is not None and 0.0 <= speed_knots <= 388.0:  # ≤ 200 m/s
                v = speed_knots * KNOT_MPS
                if v == 0.0:
                    self.vel = (0.0, 0.0, 0.0)
                elif course_deg is not None and 0.0 <= course_deg <= 360.0:
                    t = math.radians(course_deg)
                    self.vel = (v * math.sin(t), v * math.cos(t), 0.0)

    def set_gst(self, smaj: float | None, smin: float | None, orient_deg: float | None,
                lat_err: float | None, lon_err: float | None) -> None:
        if smaj and smin and orient_deg is not None and smaj > 0 and smin > 0:
            t = math.radians(orient_deg)
            ue, un = math.sin(t), math.cos(t)
            a2, b2 = smaj * smaj, smin * smin
            ee = a2 * ue * ue + b2 * un * un
            nn = a2 * un * un + b2 * ue * ue
            en = (a2 - b2) * ue * un
            self.gst = [[ee, en], [en, nn]]
            self.gst_acc = min(math.sqrt(0.5 * (ee + nn)), 10000.0)
        elif lat_err and lon_err and lat_err > 0 and lon_err > 0:
            self.gst = [[lon_err * lon_err, 0.0], [0.0, lat_err * lat_err]]
            self.gst_acc = min(math.sqrt(0.5 * (lat_err**2 + lon_err**2)), 10000.0)

    # -- result ---------------------------------------------------------------------------------------
    def epochs(self) -> list[Epoch]:
        self.flush()
        if not self.done:
            return []
        d0: date | None = next((d for d, _, _, _, _ in self.done if d is not None), None)
        if d0 is None:
            d0 = self.date or self.default_date
        if d0 is None:
            raise ObservationError(
                f"{self.source}: {len(self.done)} NMEA epochs but no date (no RMC or ZDA sentence); "
                "pass date=YYYY-MM-DD (CLI: --date) to read it"
            )
        # One epoch per instant: sentences out of order (a late RMC after the next GGA, a shuffled or
        # repeated block) reopen an instant already seen; their contents join the first epoch of that
        # instant (its fix and velocity first, satellites added) instead of making a second one.
        merged: dict[datetime, tuple[dict[tuple[Constellation, int, str | None], SatelliteObs], InitialFix | None,
                                     tuple[float, float, float] | None]] = {}
        for d, tod, sats, fix, vel in self.done:
            if d is None:
                d = d0
                if self.first_date_tod is not None and tod > self.first_date_tod + 43200.0:
                    d = d0 - timedelta(days=1)
            utc = datetime.combine(d, time(0), tzinfo=UTC) + timedelta(seconds=round(tod, 3))
            got = merged.get(utc)
            if got is None:
                merged[utc] = ({(s.constellation, s.prn, s.signal): s for s in sats}, fix, vel)
                continue
            self.stats.skip("out_of_order")
            have, f0, v0 = got
            for s in sats:
                have.setdefault((s.constellation, s.prn, s.signal), s)
            merged[utc] = (have, f0 if f0 is not None else fix, v0 if v0 is not None else vel)
        out: list[Epoch] = []
        for utc, (sat_map, fix, vel) in merged.items():
            out.append(Epoch(utc=utc, satellites=list(sat_map.values()), fix=fix, source=self.source,
                             velocity_enu_mps=vel,
                             velocity_sigma_mps=RMC_VELOCITY_SIGMA_MPS if vel is not None else None))
        self.stats.epochs += len(out)
        return out


_NON_PRINTABLE = re.compile(rb"[^\x20-\x7e]")
_SAT_FIELDS = frozenset(SatelliteObs.model_fields)
_SAT_DEFAULTS = {k: f.default for k, f in SatelliteObs.model_fields.items() if not f.is_required()}


def _sat(c: Constellation, prn: int, sig: str | None, az: float, el: float, cn0: float | None,
         tracked: bool) -> SatelliteObs:
    """A SatelliteObs from values the caller has already range-checked.

    Equivalent to ``SatelliteObs.model_construct`` (which skips validation) but about ten times faster:
    a 1 Hz multi-constellation log makes some 250 000 of these an hour.
    """
    o = SatelliteObs.__new__(SatelliteObs)
    object.__setattr__(o, "__dict__", {
        **_SAT_DEFAULTS,
        "constellation": c, "prn": prn, "signal": sig, "az_deg": az, "el_deg": el, "cn0_dbhz": cn0,
        "tracked": tracked,
    })
    object.__setattr__(o, "__pydantic_fields_set__", _SAT_FIELDS)
    object.__setattr__(o, "__pydantic_extra__", None)
    object.__setattr__(o, "__pydantic_private__", None)
    return o


def _clean(raw: bytes | str, check: bool, stats: ReadStats) -> str | None:
    """The sentence body (between ``$`` and ``*``) or None (counted)."""
    line = raw.encode("latin-1") if isinstance(raw, str) else raw
    i = line.find(b"$")
    if i < 0:
        i = line.find(b"!")
    if i < 0:
        if line.strip():
            stats.skip("garbage")
        return None
    j = line.find(b"*", i)
    if j < 0:
        if check:
            stats.skip("truncated")
            return None
        body = line[i + 1 :].rstrip()
    else:
        body = line[i + 1 : j]
        if check:
            ck = line[j + 1 : j + 3]
            if len(ck) < 2:
                stats.skip("truncated")
                return None
            try:
                want = int(ck, 16)
            except ValueError:
                stats.skip("bad_checksum")
                return None
            if functools.reduce(operator.xor, body, 0) != want:
                stats.skip("bad_checksum")
                return None
    if _NON_PRINTABLE.search(body) is not None:
        stats.skip("garbage")
        return None
    return body.decode("ascii")


def _fast(lines: Iterable[bytes | str], asm: _Assembler, check: bool, stats: ReadStats) -> None:
    for raw in lines:
        stats.lines += 1
        body = _clean(raw, check, stats)
        if body is None:
            continue
        f = body.split(",")
        head = f[0]
        if len(head) != 5 or head[0] == "P":
            stats.skip("unknown_sentence")
            continue
        talker, kind = head[:2], head[2:]
        if kind not in _KNOWN or talker not in _TALKERS:
            stats.skip("unknown_sentence")
            continue
        try:
            if kind == "GSV":
                n = len(f) - 4
                if n < 0:
                    raise ValueError("short GSV")
                signal_id = int(f[-1], 16) if n % 4 == 1 and f[-1] else None
                sats = []
                for k in range(4, 4 + (n // 4) * 4, 4):
                    if f[k]:
                        sats.append((int(f[k]), _f(f[k + 1]), _f(f[k + 2]), _f(f[k + 3])))
                if n % 4 in (2, 3):
                    stats.skip("bad_field")
                asm.gsv(talker, sats, signal_id)
            elif kind in _TIME_SENTENCES:
                if kind == "GLL":
                    if len(f) > 5 and f[5]:
                        asm.at_time(_tod(f[5]))
                elif kind == "ZDA":
                    if f[1]:
                        tod = _tod(f[1])
                        asm.at_time(tod)
                        if f[2] and f[3] and f[4]:
                            asm.set_date(date(int(f[4]), int(f[3]), int(f[2])), tod)
                elif not f[1]:
                    pass  # no time: nothing to attach
                elif kind == "GGA":
                    tod = _tod(f[1])
                    asm.at_time(tod)
                    asm.set_gga(_latlon(f[2], f[3], 2), _latlon(f[4], f[5], 3), int(f[6] or 0),
                                _f(f[8]), _f(f[9]), _f(f[11]))
                elif kind == "RMC":
                    tod = _tod(f[1])
                    asm.at_time(tod)
                    if len(f) > 9 and len(f[9]) == 6:
                        asm.set_date(_ddmmyy(f[9]), tod)
                    asm.set_rmc(f[2] == "A", _latlon(f[3], f[4], 2), _latlon(f[5], f[6], 3),
                                _f(f[7]) if len(f) > 7 else None, _f(f[8]) if len(f) > 8 else None)
                elif kind == "GNS":
                    tod = _tod(f[1])
                    asm.at_time(tod)
                    mode = f[6] if len(f) > 6 else ""
                    q = 0 if (not mode or set(mode) <= {"N"}) else 1
                    if asm.gga is None:
                        asm.set_gga(_latlon(f[2], f[3], 2), _latlon(f[4], f[5], 3), q, _f(f[8]),
                                    _f(f[9]), _f(f[10]))
                elif kind == "GST":
                    asm.at_time(_tod(f[1]))
                    asm.set_gst(_f(f[3]), _f(f[4]), _f(f[5]), _f(f[6]), _f(f[7]))
            stats.records += 1
        except (ValueError, IndexError):
            stats.skip("bad_field")


def _pynmeagps(lines: Iterable[bytes | str], asm: _Assembler, check: bool, stats: ReadStats) -> None:
    from pynmeagps import NMEAReader  # the maintained general parser (reference engine)

    def num(v: Any) -> float | None:
        return None if v == "" or v is None else float(v)

    def tod_of(t: Any) -> float | None:
        if not isinstance(t, time):
            return None
        return t.hour * 3600.0 + t.minute * 60.0 + t.second + t.microsecond * 1e-6

    for raw in lines:
        stats.lines += 1
        line = raw.encode("latin-1") if isinstance(raw, str) else raw
        i = line.find(b"$")
        if i < 0:
            if line.strip():
                stats.skip("garbage")
            continue
        j = line.find(b"*", i)
        if j < 0:
            stats.skip("truncated")
            continue
        msg_bytes = line[i : j + 3]
        try:
            msg = NMEAReader.parse(msg_bytes, validate=1 if check else 0)
        except Exception as exc:  # pynmeagps raises its own exception types for every problem
            name = type(exc).__name__
            stats.skip("bad_checksum" if "checksum" in str(exc).lower() else
                       "unknown_sentence" if "Unknown" in str(exc) or "MessageError" in name else "bad_field")
            continue
        if msg is None:
            stats.skip("unknown_sentence")
            continue
        talker, kind = msg.talker, msg.msgID
        if kind not in _KNOWN or talker not in _TALKERS:
            stats.skip("unknown_sentence")
            continue
        try:
            if kind == "GSV":
                sats = []
                for k in range(1, 5):
                    sv = getattr(msg, f"svid_{k:02d}", None)
                    if sv in (None, ""):
                        continue
                    sats.append((int(sv), num(getattr(msg, f"elv_{k:02d}", None)),
                                 num(getattr(msg, f"az_{k:02d}", None)), num(getattr(msg, f"cno_{k:02d}", None))))
                sig = getattr(msg, "signalID", None)
                signal_id = int(str(sig), 16) if sig not in (None, "") else None
                asm.gsv(talker, sats, signal_id)
            elif kind in _TIME_SENTENCES:
                tod = tod_of(getattr(msg, "time", None))
                if tod is None:
                    stats.records += 1
                    continue
                asm.at_time(tod)
                if kind == "GGA":
                    asm.set_gga(num(msg.lat), num(msg.lon), int(msg.quality or 0), num(msg.HDOP),
                                num(msg.alt), num(msg.sep))
                elif kind == "RMC":
                    d = getattr(msg, "date", None)
                    if isinstance(d, date):
                        asm.set_date(d, tod)
                    asm.set_rmc(msg.status == "A", num(msg.lat), num(msg.lon), num(getattr(msg, "spd", None)),
                                num(getattr(msg, "cog", None)))
                elif kind == "ZDA":
                    if msg.day and msg.month and msg.year:
                        asm.set_date(date(int(msg.year), int(msg.month), int(msg.day)), tod)
                elif kind == "GNS":
                    mode = str(getattr(msg, "posMode", "") or "")
                    q = 0 if (not mode or set(mode) <= {"N"}) else 1
                    if asm.gga is None:
                        asm.set_gga(num(msg.lat), num(msg.lon), q, num(msg.HDOP), num(msg.alt), num(msg.sep))
                elif kind == "GST":
                    asm.set_gst(num(msg.stdMajor), num(msg.stdMinor), num(msg.orient), num(msg.stdLat),
                                num(msg.stdLong))
            stats.records += 1
        except (ValueError, IndexError, AttributeError, TypeError):
            stats.skip("bad_field")


def parse_nmea_lines(
    lines: Iterable[bytes | str],
    *,
    source: str = "nmea",
    date: date | None = None,
    check_checksum: bool = True,
    engine: Literal["fast", "pynmeagps"] = "fast",
    stats: ReadStats | None = None,
) -> list[Epoch]:
    """Epochs from NMEA lines (bytes or str, with or without line endings).

    ``date``: the UTC date for epochs when the log has no RMC/ZDA date. ``check_checksum``: skip sentences
    whose ``*hh`` checksum is missing or wrong (turn off for logs known to carry bad checksums, e.g. some
    GGA-only truth files). Skips are counted in ``stats``. Raises :class:`ObservationError` only when epochs
    exist but no date is known.
    """
    st = stats if stats is not None else ReadStats()
    asm = _Assembler(source, date, st)
    if engine == "fast":
        _fast(lines, asm, check_checksum, st)
    elif engine == "pynmeagps":
        _pynmeagps(lines, asm, check_checksum, st)
    else:
        raise ObservationError(f"unknown NMEA engine {engine!r}; valid: 'fast', 'pynmeagps'")
    return asm.epochs()


def read_nmea(
    path: str | Path,
    *,
    date: date | None = None,
    check_checksum: bool = True,
    engine: Literal["fast", "pynmeagps"] = "fast",
    stats: ReadStats | None = None,
) -> list[Epoch]:
    """Epochs from an NMEA 0183 log file (see :func:`parse_nmea_lines`)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ObservationError(f"{p}: cannot read NMEA file: {exc}") from exc
    return parse_nmea_lines(data.splitlines(), source=f"nmea:{p.name}", date=date,
                            check_checksum=check_checksum, engine=engine, stats=stats)


def looks_like_nmea(head: bytes) -> bool:
    """True when the first bytes of a file look like NMEA 0183 (a few ``$ttsss,`` sentences)."""
    n = 0
    for line in head.splitlines()[:50]:
        i = line.find(b"$")
        if 0 <= i <= 8 and len(line) > i + 6 and line[i + 6 : i + 7] == b"," and line[i + 1 : i + 6].isalnum():
            n += 1
    return n >= 2 or (n == 1 and len(head.splitlines()) <= 2)
