"""Fixes as plain records and as GeoJSON (shadowmatch.core.export): what a thin client has without pandas."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from datetime import UTC, datetime

import numpy as np
import pytest

from shadowmatch.core.export import ELLIPSE95_SCALE, fix_records, fixes_geojson
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.fix import Fix

LAT, LON = 22.2975, 114.172
T = datetime(2021, 5, 19, 2, 30, tzinfo=UTC)


def _ok(**over: object) -> Fix:
    kw: dict[str, object] = dict(utc=T, ok=True, lat_deg=LAT, lon_deg=LON, ellipse_semi_major_m=3.0,
                                 ellipse_semi_minor_m=1.0, ellipse_azimuth_deg=30.0, radius95_m=7.0,
                                 scheme="ss33", quality="good")
    kw.update(over)
    return Fix(**kw)  # type: ignore[arg-type]


def _failed() -> Fix:
    return Fix(utc=T, ok=False, reason="no candidates", scheme="ss33")


def test_fix_records_every_field() -> None:
    recs = fix_records([_ok(), _failed()])
    assert [set(r) for r in recs] == [set(Fix.model_fields)] * 2
    assert recs[0]["utc"] == T and recs[1]["lat_deg"] is None and recs[1]["reason"] == "no candidates"
    safe = fix_records([_ok(score=float("nan"))], json_safe=True)
    assert safe[0]["utc"] == "2021-05-19T02:30:00Z" and safe[0]["score"] is None
    json.dumps(safe, allow_nan=False)


def test_geojson_one_feature_per_fix_in_order() -> None:
    gj = fixes_geojson([_ok(h_m=12.5), _failed(), _ok(lat_deg=LAT + 1e-4)])
    json.dumps(gj, allow_nan=False)
    assert gj["type"] == "FeatureCollection"
    f0, f1, f2 = gj["features"]
    assert f0["geometry"] == {"type": "Point", "coordinates": [LON, LAT, 12.5]}  # [lon, lat, h] (RFC 7946)
    assert f1["geometry"] is None and f1["properties"]["ok"] is False  # no position: null geometry, kept
    assert f2["geometry"]["coordinates"] == [LON, LAT + 1e-4]
    assert [f["properties"]["index"] for f in gj["features"]] == [0, 1, 2]
    assert {f["properties"]["kind"] for f in gj["features"]} == {"fix"}
    assert "lat_deg" not in f0["properties"] and f0["properties"]["radius95_m"] == 7.0
    assert f0["properties"]["utc"] == "2021-05-19T02:30:00Z"


def test_ellipse_polygon_is_the_95_percent_ellipse() -> None:
    a_m, b_m, az_deg = 3.0, 1.0, 30.0
    gj = fixes_geojson([_ok(), _failed(), _ok(ellipse_semi_major_m=None)], ellipses=True)
    kinds = [(f["properties"]["index"], f["properties"]["kind"]) for f in gj["features"]]
    assert kinds == [(0, "fix"), (0, "ellipse95"), (1, "fix"), (2, "fix")]  # only where there is an ellipse
    ring = gj["features"][1]["geometry"]["coordinates"][0]
    assert gj["features"][1]["geometry"]["type"] == "Polygon" and ring[0] == ring[-1]  # closed
    en = np.array([geodetic_to_enu(lat, lon, 0.0, LAT, LON, 0.0)[:2] for lon, lat in ring], dtype=float)
    # counterclockwise, as RFC 7946 wants exterior rings: positive shoelace area
    x, y = en[:, 0], en[:, 1]
    area = 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))
    assert area == pytest.approx(math.pi * (ELLIPSE95_SCALE * a_m) * (ELLIPSE95_SCALE * b_m), rel=0.01)
    r = np.hypot(x, y)
    assert r.max() == pytest.approx(ELLIPSE95_SCALE * a_m, rel=1e-3)
    assert r.min() == pytest.approx(ELLIPSE95_SCALE * b_m, rel=2e-3)
    far = en[np.argmax(r)]
    az = math.degrees(math.atan2(far[0], far[1])) % 180.0  # the major axis, clockwise from north
    assert az == pytest.approx(az_deg, abs=1.0)
    assert ELLIPSE95_SCALE == pytest.approx(2.4477, abs=1e-4)


def test_export_imports_no_pandas_or_matplotlib() -> None:
    """The thin client has neither: the export module must not need them."""
    code = ("import sys; import shadowmatch.core.export as e; "
            "e.fixes_geojson([]); "
            "bad = [m for m in ('pandas', 'matplotlib') if m in sys.modules]; assert not bad, bad")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
