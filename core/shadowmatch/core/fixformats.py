"""Fixes in the formats GNSS and GIS tools load: JSON Lines, GeoJSON, GPX 1.1, KML 2.2, NMEA 0183, RTKLIB ``.pos``.

Standard library only (a thin client has it too); CSV stays with the evaluation tables
(``shadowmatch.evaluation.tables.write_fixes_csv``), which the ``match`` command calls for ``.csv``. One writer
per format in :data:`WRITERS`, chosen by :func:`format_for` from ``--format`` or the file's extension::

    from shadowmatch.core.fixformats import format_for, write_fixes
    with open("drive.gpx", "w", encoding="utf-8", newline="") as f:
        write_fixes(fixes, f, format_for("drive.gpx"))

What each format carries, and where the uncertainty goes (docs/matching.md, "Output formats"):

========  ===================================================  ==============================================
format    one epoch is                                         uncertainty
========  ===================================================  ==============================================
jsonl     one :class:`~shadowmatch.core.match.fix.Fix` as JSON        every field of the Fix
geojson   a Point Feature (null geometry without a fix)         the Fix's fields as properties, and the 95 %
                                                               ellipse as a Polygon Feature (``ellipse95``)
gpx       a ``trkpt`` (``ele``, ``time``, ``sat``); a new        ``<extensions>`` in the ``urn:shadowmatch:gpx:1``
          ``trkseg`` after each epoch without a fix             namespace: radius95_m, sigmas, ellipse, quality
kml       a Placemark with TimeStamp and Point, a LineString   ``ExtendedData`` per Placemark, and the 95 %
          of the track, the 95 % ellipses as Polygons          ellipse Polygons in their own Folder
nmea      GGA + RMC + GST (talker ``GN``); GGA quality 0 and    **GST**: the 1-σ error ellipse (semi-major,
          RMC status V for an epoch without a fix              semi-minor, orientation) and σ lat / σ lon [m].
                                                               GGA's HDOP is a dilution of precision, not a
                                                               radius: left empty, never filled with one.
pos       a line of RTKLIB's solution format (lat/lon/height,  sdn, sde [m] and sdne (RTKLIB's signed √|c_ne|)
          time in UTC, Q = 5 "single"); no line without a fix  from the covariance; sdu, sdeu, sdun are 0
                                                               (no vertical uncertainty is estimated)
========  ===================================================  ==============================================

Heights: ``h_m`` is the archive's vertical datum plus ``MatchConfig.height_offset_m`` (``Fix.h_m``). The ``pos``
header says ``ellipsoidal`` only when the caller says the heights are (``height_datum``); GGA's altitude field
is that height and its geoid separation is left empty. Non-finite numbers are written as empty fields.
Quality strings are passed through as they are (the set grows; no writer rejects one it does not know).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Sequence
from datetime import UTC, datetime
from pathlib import PurePath
from typing import TYPE_CHECKING, Any, TextIO
from xml.sax.saxutils import escape, quoteattr

from shadowmatch.core.errors import InputError

if TYPE_CHECKING:  # the CLI imports FORMATS when it starts: pydantic (with Fix) only when writing
    from shadowmatch.core.match.fix import Fix

__all__ = [
    "EXTENSIONS",
    "FORMATS",
    "GPX_NS",
    "WRITERS",
    "format_for",
    "nmea_checksum",
    "write_fixes",
    "write_geojson",
    "write_gpx",
    "write_jsonl",
    "write_kml",
    "write_nmea",
    "write_pos",
]

GPX_NS = "urn:shadowmatch:gpx:1"
"""The XML namespace of the GPX extension elements (radius95_m, sigma_east_m, …)."""

FORMATS: tuple[str, ...] = ("csv", "jsonl", "geojson", "gpx", "kml", "nmea", "pos")
"""Every output format of ``shadowmatch match`` (csv is written by the evaluation tables)."""

EXTENSIONS: dict[str, str] = {
    ".csv": "csv", ".jsonl": "jsonl", ".ndjson": "jsonl", ".geojson": "geojson", ".gpx": "gpx", ".kml": "kml",
    ".nmea": "nmea", ".nme": "nmea", ".pos": "pos",
}
"""File extension → format."""


def format_for(path: str | PurePath | None, explicit: str | None = None) -> str:
    """The format of an output: ``explicit`` if given, else from ``path``'s extension.

    Raises :class:`InputError` for an unknown format, or when neither says one (``-`` has no extension)."""
    if explicit:
        fmt = explicit.lower()
        if fmt not in FORMATS:
            raise InputError(f"unknown output format {explicit!r}; valid: {', '.join(FORMATS)}")
        return fmt
    suffix = PurePath(str(path or "")).suffix.lower()
    if suffix in EXTENSIONS:
        return EXTENSIONS[suffix]
    where = "standard output ('-')" if str(path) == "-" else f"{path!s}"
    raise InputError(
        f"cannot tell the output format of {where} from its extension {suffix or '(none)'!r}: name it "
        f"with --format ({', '.join(FORMATS)}) or use one of {', '.join(sorted(EXTENSIONS))}"
    )


# --- helpers ----------------------------------------------------------------------------------------------


def _finite(v: float | None) -> float | None:
    return v if v is not None and math.isfinite(v) else None


def _has_position(f: Fix) -> bool:
    return bool(f.ok) and _finite(f.lat_deg) is not None and _finite(f.lon_deg) is not None


def _utc(f: Fix) -> datetime:
    t = f.utc
    return t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)


def _iso(f: Fix) -> str:
    return _utc(f).isoformat().replace("+00:00", "Z")


def _num(v: float | None, fmt: str) -> str:
    v = _finite(v)
    return "" if v is None else format(v, fmt)


def _sigmas(f: Fix) -> tuple[float | None, float | None, float | None]:
    """(σ east, σ north [m], covariance east-north [m²]) from the fix."""
    se, sn, cen = _finite(f.sigma_east_m), _finite(f.sigma_north_m), None
    cov = f.cov_en_m2
    if cov is not None and len(cov) == 2 and all(len(r) == 2 for r in cov):
        ee, en, nn = cov[0][0], cov[0][1], cov[1][1]
        if se is None and math.isfinite(ee) and ee >= 0:
            se = math.sqrt(ee)
        if sn is None and math.isfinite(nn) and nn >= 0:
            sn = math.sqrt(nn)
        cen = _finite(en)
    return se, sn, cen


# --- JSON Lines and GeoJSON ---------------------------------------------------------------------------------


def write_jsonl(fixes: Iterable[Fix], out: TextIO, **_options: Any) -> int:
    """One Fix per line, every field (``Fix.model_validate_json`` reads a line back)."""
    n = 0
    for f in fixes:
        out.write(f.model_dump_json() + "\n")
        n += 1
    return n


def write_geojson(fixes: Iterable[Fix], out: TextIO, **_options: Any) -> int:
    """A FeatureCollection (RFC 7946): one Feature per fix and one per 95 % ellipse (:mod:`.export`)."""
    from shadowmatch.core.export import fixes_geojson

    items = list(fixes)
    json.dump(fixes_geojson(items, ellipses=True), out, allow_nan=False)
    out.write("\n")
    return len(items)


# --- GPX 1.1 ----------------------------------------------------------------------------------------------


def _gpx_extensions(f: Fix) -> str:
    se, sn, _ = _sigmas(f)
    items = [("radius95_m", f.radius95_m), ("sigma_east_m", se), ("sigma_north_m", sn),
             ("ellipse_semi_major_m", f.ellipse_semi_major_m), ("ellipse_semi_minor_m", f.ellipse_semi_minor_m),
             ("ellipse_azimuth_deg", f.ellipse_azimuth_deg)]
    parts = [f"<sm:{k}>{v:.3f}</sm:{k}>" for k, v in items if _finite(v) is not None]
    parts.append(f"<sm:quality>{escape(str(f.quality))}</sm:quality>")
    if f.scheme:
        parts.append(f"<sm:scheme>{escape(f.scheme)}</sm:scheme>")
    return "<extensions>" + "".join(parts) + "</extensions>"


def write_gpx(fixes: Iterable[Fix], out: TextIO, *, name: str = "shadowmatch", **_options: Any) -> int:
    """A GPX 1.1 track: one ``trkpt`` per fix with a position, a new ``trkseg`` after each gap (epochs
    without a fix are not points: GPX has no point without coordinates). Returns the points written."""
    out.write('<?xml version="1.0" encoding="UTF-8"?>\n')
    out.write(f'<gpx version="1.1" creator="shadowmatch" xmlns="http://www.topografix.com/GPX/1/1" '
              f'xmlns:sm="{GPX_NS}">\n')
    out.write(f"<trk><name>{escape(name)}</name>\n")
    n, open_seg = 0, False
    for f in fixes:
        if not _has_position(f):
            if open_seg:
                out.write("</trkseg>\n")
                open_seg = False
            continue
        if not open_seg:
            out.write("<trkseg>\n")
            open_seg = True
        assert f.lat_deg is not None and f.lon_deg is not None
        ele = f"<ele>{f.h_m:.3f}</ele>" if _finite(f.h_m) is not None else ""
        sat = f"<sat>{int(f.n_satellites)}</sat>" if f.n_satellites else ""
        out.write(f'<trkpt lat="{f.lat_deg:.9f}" lon="{f.lon_deg:.9f}">{ele}<time>{_iso(f)}</time>{sat}'
                  f"{_gpx_extensions(f)}</trkpt>\n")
        n += 1
    if open_seg:
        out.write("</trkseg>\n")
    out.write("</trk>\n</gpx>\n")
    return n


# --- KML 2.2 ----------------------------------------------------------------------------------------------


def _kml_coords(lon: float, lat: float, h: float | None = None) -> str:
    return f"{lon:.9f},{lat:.9f}" + (f",{h:.3f}" if h is not None else "")


def write_kml(fixes: Iterable[Fix], out: TextIO, *, name: str = "shadowmatch", **_options: Any) -> int:
    """A KML 2.2 Document: a Folder of fix Placemarks (TimeStamp, Point, ExtendedData with the uncertainty),
    the track as a LineString and the 95 % ellipses as Polygons. Returns the fixes written."""
    from shadowmatch.core.export import ellipse_ring

    items = [f for f in fixes if _has_position(f)]
    out.write('<?xml version="1.0" encoding="UTF-8"?>\n<kml xmlns="http://www.opengis.net/kml/2.2">\n<Document>\n')
    out.write(f"<name>{escape(name)}</name>\n")
    out.write('<Style id="fix"><IconStyle><color>ffff5000</color><scale>0.6</scale></IconStyle></Style>\n'
              '<Style id="track"><LineStyle><color>ffff5000</color><width>2</width></LineStyle></Style>\n'
              '<Style id="ellipse"><LineStyle><color>ffff5000</color><width>1</width></LineStyle>'
              "<PolyStyle><color>33ff5000</color></PolyStyle></Style>\n")
    out.write("<Folder><name>fixes</name>\n")
    for i, f in enumerate(items):
        assert f.lat_deg is not None and f.lon_deg is not None
        se, sn, _ = _sigmas(f)
        data = [("quality", str(f.quality)), ("scheme", f.scheme), ("radius95_m", _num(f.radius95_m, ".3f")),
                ("sigma_east_m", _num(se, ".3f")), ("sigma_north_m", _num(sn, ".3f")),
                ("ellipse_semi_major_m", _num(f.ellipse_semi_major_m, ".3f")),
                ("ellipse_semi_minor_m", _num(f.ellipse_semi_minor_m, ".3f")),
                ("ellipse_azimuth_deg", _num(f.ellipse_azimuth_deg, ".2f")), ("n_satellites", str(f.n_satellites))]
        ext = "".join(f"<Data name={quoteattr(k)}><value>{escape(v)}</value></Data>" for k, v in data if v != "")
        out.write(f"<Placemark><name>{i + 1}</name><styleUrl>#fix</styleUrl><TimeStamp><when>{_iso(f)}</when>"
                  f"</TimeStamp><ExtendedData>{ext}</ExtendedData><Point><coordinates>"
                  f"{_kml_coords(f.lon_deg, f.lat_deg, _finite(f.h_m))}</coordinates></Point></Placemark>\n")
    out.write("</Folder>\n")
    if len(items) >= 2:
        coords = " ".join(_kml_coords(f.lon_deg, f.lat_deg) for f in items if f.lon_deg is not None
                          and f.lat_deg is not None)
        out.write(f"<Placemark><name>track</name><styleUrl>#track</styleUrl><LineString><tessellate>1</tessellate>"
                  f"<coordinates>{coords}</coordinates></LineString></Placemark>\n")
    out.write("<Folder><name>95 % ellipses</name>\n")
    for i, f in enumerate(items):
        ring = ellipse_ring(f)
        if ring is None:
            continue
        coords = " ".join(f"{lon:.9f},{lat:.9f}" for lon, lat in ring)
        out.write(f"<Placemark><name>{i + 1}</name><styleUrl>#ellipse</styleUrl><Polygon><outerBoundaryIs>"
                  f"<LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
                  f"</Placemark>\n")
    out.write("</Folder>\n</Document>\n</kml>\n")
    return len(items)


# --- NMEA 0183 --------------------------------------------------------------------------------------------


def nmea_checksum(body: str) -> str:
    """The two hex digits of an NMEA sentence body (between ``$`` and ``*``)."""
    c = 0
    for ch in body.encode("ascii"):
        c ^= ch
    return f"{c:02X}"


def _sentence(body: str) -> str:
    return f"${body}*{nmea_checksum(body)}\r\n"


def _nmea_angle(v: float, deg_digits: int) -> str:
    """|v| [deg] as NMEA's ``(d)ddmm.mmmmmmm`` (minutes rounded to 7 decimals without reaching 60)."""
    a = abs(v)
    d = int(a)
    m = (a - d) * 60.0
    if round(m, 7) >= 60.0:
        d, m = d + 1, 0.0
    return f"{d:0{deg_digits}d}{m:010.7f}"


def _nmea_lat(lat: float) -> tuple[str, str]:
    return _nmea_angle(lat, 2), "N" if lat >= 0 else "S"


def _nmea_lon(lon: float) -> tuple[str, str]:
    return _nmea_angle(lon, 3), "E" if lon >= 0 else "W"


def write_nmea(fixes: Iterable[Fix], out: TextIO, *, talker: str = "GN", **_options: Any) -> int:
    """GGA, RMC and GST per epoch with the matched position (see the module for what goes where)."""
    n = 0
    for f in fixes:
        t = _utc(f)
        hms = f"{t:%H%M%S}.{t.microsecond // 10000:02d}"
        ddmmyy = f"{t:%d%m%y}"
        if _has_position(f):
            assert f.lat_deg is not None and f.lon_deg is not None
            la, ns = _nmea_lat(f.lat_deg)
            lo, ew = _nmea_lon(f.lon_deg)
            alt = _num(f.h_m, ".3f")
            nsat = f"{min(int(f.n_satellites), 99):02d}"
            out.write(_sentence(f"{talker}GGA,{hms},{la},{ns},{lo},{ew},1,{nsat},,{alt},M,,M,,"))
            out.write(_sentence(f"{talker}RMC,{hms},A,{la},{ns},{lo},{ew},,,{ddmmyy},,,A"))
            se, sn, _ = _sigmas(f)
            out.write(_sentence(
                f"{talker}GST,{hms},,{_num(f.ellipse_semi_major_m, '.3f')},{_num(f.ellipse_semi_minor_m, '.3f')},"
                f"{_num(f.ellipse_azimuth_deg, '.1f')},{_num(sn, '.3f')},{_num(se, '.3f')},"))
        else:
            out.write(_sentence(f"{talker}GGA,{hms},,,,,0,00,,,M,,M,,"))
            out.write(_sentence(f"{talker}RMC,{hms},V,,,,,,,{ddmmyy},,,N"))
        n += 1
    return n


# --- RTKLIB .pos ------------------------------------------------------------------------------------------

POS_Q_SINGLE = 5
"""RTKLIB's solution quality for every shadow-matching fix: 5 "single" (no carrier phase, no corrections)."""


def write_pos(fixes: Iterable[Fix], out: TextIO, *, height_datum: str | None = None, **_options: Any) -> int:
    """RTKLIB's solution format (``outsolhead``/``outsols`` with ``lat/lon/height``, time in UTC): one line per
    fix with a position; ``%`` header lines. Returns the lines written."""
    ell = (height_datum or "").lower() in ("ellipsoidal", "ellipsoid", "wgs84", "wgs84 ellipsoid")
    out.write("% program   : shadowmatch (shadow matching; Q=5 for every fix)\n")
    if height_datum:
        out.write(f"% height    : {height_datum}\n")
    out.write(f"% (lat/lon/height=WGS84/{'ellipsoidal' if ell else 'geodetic'},Q=1:fix,2:float,3:sbas,4:dgps,"
              "5:single,6:ppp,ns=# of satellites)\n")
    out.write("%  UTC                   latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)"
              "  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n")
    n = 0
    for f in fixes:
        if not _has_position(f):
            continue
        assert f.lat_deg is not None and f.lon_deg is not None
        t = _utc(f)
        stamp = f"{t:%Y/%m/%d %H:%M:%S}.{t.microsecond // 1000:03d}"
        se, sn, cen = _sigmas(f)
        sdne = 0.0 if cen is None else math.copysign(math.sqrt(abs(cen)), cen)
        h = _finite(f.h_m) or 0.0
        out.write(f"{stamp} {f.lat_deg:14.9f} {f.lon_deg:14.9f} {h:10.4f} {POS_Q_SINGLE:3d} "
                  f"{min(int(f.n_satellites), 999):3d} {sn or 0.0:8.4f} {se or 0.0:8.4f} {0.0:8.4f} "
                  f"{sdne:8.4f} {0.0:8.4f} {0.0:8.4f} {0.0:6.2f} {0.0:6.1f}\n")
        n += 1
    return n


Writer = Callable[..., int]

WRITERS: dict[str, Writer] = {
    "jsonl": write_jsonl, "geojson": write_geojson, "gpx": write_gpx, "kml": write_kml, "nmea": write_nmea,
    "pos": write_pos,
}
"""Format → writer ``(fixes, out, **options) -> count``; a new format is one function and one line here."""


def write_fixes(fixes: Sequence[Fix] | Iterable[Fix], out: TextIO, fmt: str, **options: Any) -> int:
    """Write ``fixes`` to the text stream ``out`` in format ``fmt`` (not ``csv``: see the module)."""
    writer = WRITERS.get(fmt)
    if writer is None:
        raise InputError(f"no writer for the format {fmt!r} here; valid: {', '.join(WRITERS)}")
    return writer(fixes, out, **options)

