"""Every output format of ``shadowmatch match`` read back with a reader its users have (core/fixformats.py).

GPX with gpxpy, NMEA with pynmeagps (checksums validated), RTKLIB ``.pos`` with RTKLIB's own ``readsol``
(pyrtklib) and as a whitespace table the way Python users load it (pandas, ``%`` comment lines), GeoJSON with
the geojson-pydantic models, KML with fastkml, JSON Lines with the Fix model itself. Positions round-trip to
1e-7°, and the uncertainty arrives where each format has room for it.
"""

from __future__ import annotations

import io
import json
import math
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.export import ELLIPSE95_SCALE
from shadowmatch.core.fixformats import EXTENSIONS, FORMATS, GPX_NS, WRITERS, format_for, write_fixes
from shadowmatch.core.match.fix import Fix

LAT, LON = 22.2975123, 114.1721456
T0 = datetime(2021, 5, 19, 2, 30, 0, 500000, tzinfo=UTC)


def _fixes() -> list[Fix]:
    """Three fixes, a gap without a fix, and one more: south and west of 0 too (negative coordinates)."""
    out = []
    for i in range(3):
        out.append(Fix(utc=T0 + timedelta(seconds=i), ok=True, lat_deg=LAT + i * 1e-5, lon_deg=LON - i * 2e-5,
                       h_m=5.25 + i, sigma_east_m=1.5, sigma_north_m=3.0 + i,
                       cov_en_m2=[[2.25, -0.8], [-0.8, (3.0 + i) ** 2]], ellipse_semi_major_m=3.1 + i,
                       ellipse_semi_minor_m=1.4, ellipse_azimuth_deg=12.5, radius95_m=7.5 + i, n_satellites=14,
                       quality="good" if i else "fair", scheme="ss33"))
    out.append(Fix(utc=T0 + timedelta(seconds=3), ok=False, reason="no candidates within 30 m", scheme="ss33"))
    out.append(Fix(utc=T0 + timedelta(seconds=4), ok=True, lat_deg=-33.8688, lon_deg=-151.2093,
                   h_m=None, sigma_east_m=2.0, sigma_north_m=2.0, radius95_m=4.9, n_satellites=9,
                   quality="fair", scheme="ss33"))
    return out


def _text(fmt: str, fixes: list[Fix] | None = None, **kw: object) -> str:
    buf = io.StringIO()
    write_fixes(fixes if fixes is not None else _fixes(), buf, fmt, **kw)
    return buf.getvalue()


def test_formats_by_extension_and_explicitly() -> None:
    for ext, fmt in EXTENSIONS.items():
        assert format_for(f"out/drive{ext.upper()}") == fmt
    assert set(EXTENSIONS.values()) == set(FORMATS) and set(WRITERS) == set(FORMATS) - {"csv"}
    assert format_for("-", "GPX") == "gpx" and format_for("x.csv", "kml") == "kml"
    with pytest.raises(InputError, match=r"\.txt.*--format"):
        format_for("out.txt")
    with pytest.raises(InputError, match="standard output"):
        format_for("-")
    with pytest.raises(InputError, match="valid: csv, jsonl"):
        format_for("a.csv", "shp")


def test_jsonl_every_field() -> None:
    lines = _text("jsonl").splitlines()
    assert [Fix.model_validate_json(x) for x in lines] == _fixes()


def test_geojson_validates_against_the_geojson_models() -> None:
    from geojson_pydantic import FeatureCollection

    gj = json.loads(_text("geojson"))
    fc = FeatureCollection.model_validate(gj)
    fixes = [f for f in fc.features if f.properties and f.properties["kind"] == "fix"]
    ellipses = [f for f in fc.features if f.properties and f.properties["kind"] == "ellipse95"]
    assert len(fixes) == 5 and len(ellipses) == 3  # the ellipses of the fixes that have one
    assert fixes[0].geometry is not None and fixes[0].geometry.type == "Point"
    assert list(fixes[0].geometry.coordinates)[:2] == pytest.approx([LON, LAT])
    assert fixes[3].geometry is None and fixes[3].properties["reason"] == "no candidates within 30 m"
    assert fixes[0].properties["radius95_m"] == 7.5 and fixes[0].properties["quality"] == "fair"
    assert ellipses[0].geometry is not None and ellipses[0].geometry.type == "Polygon"


def test_gpx_reads_back_with_gpxpy() -> None:
    import gpxpy

    gpx = gpxpy.parse(_text("gpx"))
    (trk,) = gpx.tracks
    assert [len(s.points) for s in trk.segments] == [3, 1]  # a new segment after the epoch without a fix
    src = [f for f in _fixes() if f.ok]
    pts = [p for s in trk.segments for p in s.points]
    for p, f in zip(pts, src, strict=True):
        assert p.latitude == pytest.approx(f.lat_deg, abs=1e-9) and p.longitude == pytest.approx(f.lon_deg, abs=1e-9)
        assert p.time is not None and abs((p.time - f.utc).total_seconds()) < 1e-6
        assert p.satellites == f.n_satellites
        assert p.elevation == (pytest.approx(f.h_m, abs=1e-3) if f.h_m is not None else None)
        ext = {e.tag.split("}")[1]: e.text for e in p.extensions}
        assert all(e.tag.startswith("{" + GPX_NS + "}") for e in p.extensions)
        assert float(ext["radius95_m"]) == pytest.approx(f.radius95_m, abs=1e-3)
        assert float(ext["sigma_north_m"]) == pytest.approx(f.sigma_north_m, abs=1e-3)
        assert ext["quality"] == f.quality
        assert p.horizontal_dilution is None  # HDOP is no radius: not written
    assert "HDOP" not in _text("gpx").upper()


def test_nmea_reads_back_with_pynmeagps() -> None:
    from pynmeagps import NMEAReader

    text = _text("nmea")
    msgs = [NMEAReader.parse(line.encode(), validate=1) for line in text.splitlines()]  # checksums checked
    assert [m.msgID for m in msgs] == ["GGA", "RMC", "GST"] * 3 + ["GGA", "RMC"] + ["GGA", "RMC", "GST"]
    fixes = _fixes()
    ok = [f for f in fixes if f.ok]
    ggas = [m for m in msgs if m.msgID == "GGA"]
    for m, f in zip(ggas, fixes, strict=True):
        assert m.talker == "GN"
        if f.ok:
            assert m.quality == 1 and m.lat == pytest.approx(f.lat_deg, abs=1e-7) and m.lon == pytest.approx(f.lon_deg, abs=1e-7)
            assert m.numSV == f.n_satellites and m.HDOP == ""  # HDOP is no radius: left empty
            assert m.alt == (pytest.approx(f.h_m, abs=1e-3) if f.h_m is not None else "")
            assert m.time.strftime("%H%M%S") == f.utc.strftime("%H%M%S")
        else:
            assert m.quality == 0 and m.lat == "" and m.lon == ""
    rmcs = [m for m in msgs if m.msgID == "RMC"]
    assert [m.status for m in rmcs] == ["A", "A", "A", "V", "A"]
    assert rmcs[0].date.strftime("%Y-%m-%d") == "2021-05-19"
    gsts = [m for m in msgs if m.msgID == "GST"]
    for m, f in zip(gsts, ok, strict=True):  # the 1-σ ellipse and σ lat/lon: where NMEA carries uncertainty
        if f.ellipse_semi_major_m is not None:
            assert m.stdMajor == pytest.approx(f.ellipse_semi_major_m, abs=1e-3)
            assert m.stdMinor == pytest.approx(f.ellipse_semi_minor_m, abs=1e-3)
        else:
            assert m.stdMajor == "" and m.stdMinor == ""
        assert m.stdLat == pytest.approx(f.sigma_north_m, abs=1e-3)
        assert m.stdLong == pytest.approx(f.sigma_east_m, abs=1e-3)
    assert gsts[0].orient == pytest.approx(12.5, abs=0.05)


def _pos_rows(text: str) -> list[list[str]]:
    return [line.split() for line in text.splitlines() if line and not line.startswith("%")]


def test_pos_reads_back_as_rtklib_writes_it(tmp_path: Path) -> None:
    """The layout of RTKLIB's solution files: ``%`` header lines, the column line, then whitespace columns."""
    text = _text("pos", height_datum="MSL")
    header = [line for line in text.splitlines() if line.startswith("%")]
    cols = header[-1].lstrip("%").split()
    assert cols[:2] == ["UTC", "latitude(deg)"] and cols[-2:] == ["age(s)", "ratio"]
    assert "WGS84/geodetic" in "\n".join(header)  # MSL heights are not said to be ellipsoidal
    assert "ellipsoidal" in _text("pos", height_datum="ellipsoidal").splitlines()[1]
    rows = _pos_rows(text)
    ok = [f for f in _fixes() if f.ok]
    assert len(rows) == len(ok) and all(len(r) == len(cols) + 1 for r in rows)  # date and time: two fields
    for r, f in zip(rows, ok, strict=True):
        t = datetime.strptime(f"{r[0]} {r[1]}", "%Y/%m/%d %H:%M:%S.%f").replace(tzinfo=UTC)
        assert abs((t - f.utc).total_seconds()) < 1e-3
        lat, lon, q, ns, sdn, sde, sdne = float(r[2]), float(r[3]), int(r[5]), int(r[6]), float(r[7]), float(r[8]), float(r[10])
        assert lat == pytest.approx(f.lat_deg, abs=1e-9) and lon == pytest.approx(f.lon_deg, abs=1e-9)
        assert q == 5 and ns == f.n_satellites
        assert sdn == pytest.approx(f.sigma_north_m, abs=1e-4) and sde == pytest.approx(f.sigma_east_m, abs=1e-4)
        if f.cov_en_m2:
            assert sdne == pytest.approx(-math.sqrt(0.8), abs=1e-4)  # RTKLIB's signed √|c_ne|


def test_pos_reads_back_with_rtklib_readsol(tmp_path: Path) -> None:
    """RTKLIB's own reader of solution files (``readsol``, through pyrtklib) reads every fix back."""
    import pyrtklib as rk

    p = tmp_path / "fixes.pos"
    p.write_text(_text("pos"), encoding="ascii")
    buf = rk.solbuf_t()
    assert rk.readsol([str(p)], 1, buf) == 1
    ok = [f for f in _fixes() if f.ok]
    assert buf.n == len(ok)
    for i, f in enumerate(ok):
        sol = buf.data[i]
        rr, llh = rk.Arr1Ddouble(3), rk.Arr1Ddouble(3)
        for j in range(3):
            rr[j] = sol.rr[j]
        rk.ecef2pos(rr, llh)
        assert math.degrees(llh[0]) == pytest.approx(f.lat_deg, abs=1e-8)
        assert math.degrees(llh[1]) == pytest.approx(f.lon_deg, abs=1e-8)
        assert sol.stat == rk.SOLQ_SINGLE and sol.ns == f.n_satellites
        # RTKLIB keeps the covariance in ECEF (qr: xx, yy, zz, xy, yz, zx): back to east/north here
        q = [sol.qr[j] for j in range(6)]
        cov_xyz = np.array([[q[0], q[3], q[5]], [q[3], q[1], q[4]], [q[5], q[4], q[2]]])
        sp, cp, sl, cl = math.sin(llh[0]), math.cos(llh[0]), math.sin(llh[1]), math.cos(llh[1])
        e = np.array([[-sl, cl, 0.0], [-sp * cl, -sp * sl, cp], [cp * cl, cp * sl, sp]])
        cov_enu = e @ cov_xyz @ e.T
        assert math.sqrt(cov_enu[0, 0]) == pytest.approx(f.sigma_east_m, abs=1e-3)
        assert math.sqrt(cov_enu[1, 1]) == pytest.approx(f.sigma_north_m, abs=1e-3)
        if f.cov_en_m2:
            assert cov_enu[0, 1] == pytest.approx(f.cov_en_m2[0][1], abs=1e-3)


def test_kml_reads_back_with_fastkml() -> None:
    from fastkml import kml

    text = _text("kml")
    k = kml.KML.from_string(text.encode())
    (doc,) = k.features
    folders = {f.name: f for f in doc.features if hasattr(f, "features")}
    placemarks = list(folders["fixes"].features)
    ok = [f for f in _fixes() if f.ok]
    assert len(placemarks) == len(ok)
    for pm, f in zip(placemarks, ok, strict=True):
        x, y, *_ = pm.geometry.coords[0]
        assert x == pytest.approx(f.lon_deg, abs=1e-9) and y == pytest.approx(f.lat_deg, abs=1e-9)
        data = {d.name: d.value for d in pm.extended_data.elements}
        assert float(data["radius95_m"]) == pytest.approx(f.radius95_m, abs=1e-3) and data["quality"] == f.quality
        assert pm.times.timestamp.dt == f.utc or abs((pm.times.timestamp.dt - f.utc).total_seconds()) < 1e-6
    assert len(list(folders["95 % ellipses"].features)) == 3
    track = [f for f in doc.features if getattr(f, "name", None) == "track"]
    assert len(track) == 1 and len(track[0].geometry.coords) == len(ok)


def test_ellipse_in_the_gst_is_the_1_sigma_one_and_the_polygons_the_95_percent_one() -> None:
    """The formats disagree on the confidence level: NMEA GST and RTKLIB carry 1-σ, the polygons 95 %."""
    f = _fixes()[1]
    gj = json.loads(_text("geojson", [f]))
    ring = gj["features"][1]["geometry"]["coordinates"][0]
    from shadowmatch.core.geodesy import geodetic_to_enu

    d = [math.hypot(*geodetic_to_enu(la, lo, 0.0, f.lat_deg, f.lon_deg, 0.0)[:2]) for lo, la in ring]
    assert max(d) == pytest.approx(ELLIPSE95_SCALE * (f.ellipse_semi_major_m or 0), rel=0.01)


def test_non_finite_numbers_become_empty_fields() -> None:
    f = Fix(utc=T0, ok=True, lat_deg=LAT, lon_deg=LON, h_m=float("nan"), sigma_east_m=float("inf"),
            radius95_m=float("nan"), n_satellites=4, quality="poor")
    for fmt in WRITERS:
        text = _text(fmt, [f])
        assert "nan" not in text.lower() and "inf" not in text.lower().replace("info", ""), fmt
