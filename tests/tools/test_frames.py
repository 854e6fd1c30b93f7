"""DataFrames and GeoJSON of fixes and errors (:mod:`shadowmatch.evaluation.frames`), for notebooks."""

from __future__ import annotations

import json
import math
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import pandas as pd  # the tools' test extra brings it
import pytest

from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.obs.observations import utc_to_gps_millis
from shadowmatch.evaluation.frames import errors_frame, errors_geojson, fixes_frame, results_frame
from shadowmatch.evaluation.metrics import ErrorSet, compare, error_stats
from shadowmatch.evaluation.simulation import TruthRow
from shadowmatch.evaluation.tables import fix_table, truth_from_rows
from tests.support.canyon import LAT0, LON0

T0 = datetime(2024, 5, 1, 2, 0, tzinfo=UTC)
OFFSETS_EN = [(1.0, 0.0), None, (-2.0, 3.0), (0.5, -1.0)]
"""The fixes' east/north offsets from the truth [m] (None: no fix); the street runs north–south."""


def _ll(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
    return float(lat), float(lon)


def _case() -> tuple[Any, list[Fix]]:
    rows = [TruthRow(T0 + timedelta(seconds=i), utc_to_gps_millis(T0 + timedelta(seconds=i)), LAT0, LON0, 1.5,
                     0.0, 0) for i in range(len(OFFSETS_EN))]
    ilat, ilon = _ll(8.0, 0.0)
    fixes = []
    for i, off in enumerate(OFFSETS_EN):
        utc = T0 + timedelta(seconds=i)
        if off is None:
            fixes.append(Fix(utc=utc, ok=False, reason="no candidates", scheme="ss33", init_lat_deg=ilat,
                             init_lon_deg=ilon))
        else:
            lat, lon = _ll(*off)
            fixes.append(Fix(utc=utc, ok=True, lat_deg=lat, lon_deg=lon, scheme="ss33", quality="good",
                             radius95_m=4.0, cov_en_m2=[[1.0, 0.0], [0.0, 4.0]], init_lat_deg=ilat,
                             init_lon_deg=ilon))
    return truth_from_rows(rows), fixes


def test_fixes_frame_has_every_field_typed() -> None:
    _, fixes = _case()
    df = fixes_frame(fixes)
    assert list(df.columns) == list(Fix.model_fields) and len(df) == len(fixes)
    assert isinstance(df["utc"].dtype, pd.DatetimeTZDtype) and str(df["utc"].dt.tz) == "UTC"
    assert df["utc"].iloc[2].to_pydatetime() == fixes[2].utc
    assert df["ok"].tolist() == [True, False, True, True]
    assert df["lat_deg"].dtype == np.float64 and math.isnan(df["lat_deg"].iloc[1])  # no fix: NaN, not None
    assert df["lat_deg"].iloc[0] == fixes[0].lat_deg and df["reason"].iloc[1] == "no candidates"
    assert df["cov_en_m2"].iloc[0] == [[1.0, 0.0], [0.0, 4.0]]


def test_errors_frame_and_results_frame_hold_what_compare_computed() -> None:
    truth, fixes = _case()
    errors = compare(truth, {"SS33": fix_table(fixes)}, street="truth")
    df = errors_frame(errors)
    assert list(df["method"].unique()) == list(errors) == ["conventional", "SS33"]
    ss = df[df["method"] == "SS33"].reset_index(drop=True)
    assert len(ss) == len(OFFSETS_EN)
    np.testing.assert_allclose(ss["cross_m"], errors["SS33"].cross_m, equal_nan=True)
    for i, off in enumerate(OFFSETS_EN):
        if off is None:
            assert math.isnan(ss["lat_deg"][i]) and math.isnan(ss["horizontal_m"][i])
            continue
        # the row's estimate and truth positions are the ones compared: their offset is the error
        e, n, _ = geodetic_to_enu(ss["lat_deg"][i], ss["lon_deg"][i], 0.0, ss["truth_lat_deg"][i],
                                  ss["truth_lon_deg"][i], 0.0)
        assert (float(e), float(n)) == pytest.approx(off, abs=1e-6)
        assert ss["horizontal_m"][i] == pytest.approx(math.hypot(*off), abs=1e-6)
        assert abs(ss["cross_m"][i]) == pytest.approx(abs(off[0]), abs=1e-6)  # across a north–south street
    # absolute GPS times become UTC timestamps
    assert ss["utc"][0].to_pydatetime() == T0
    # one ErrorSet alone: method ""
    assert errors_frame(errors["SS33"])["method"].unique().tolist() == [""]

    results = {k: error_stats(v) for k, v in errors.items()}
    table = results_frame(results)
    assert table.index.tolist() == ["conventional", "SS33"]
    assert table.loc["SS33", "availability"] == results["SS33"]["availability"] == 0.75
    assert table.loc["SS33", "cross.mean_abs_m"] == pytest.approx(results["SS33"]["cross"]["mean_abs_m"])
    assert table.loc["conventional", "success_cross.le_5m"] == results["conventional"]["success_cross"]["le_5m"]


def test_errors_frame_keeps_times_of_week_as_seconds() -> None:
    es = ErrorSet(np.array([1.0]), np.array([0.0]), np.array([1.0]), 1, t_s=np.array([3600.0]),
                  lat_deg=np.array([LAT0]), lon_deg=np.array([LON0]), truth_lat_deg=np.array([LAT0]),
                  truth_lon_deg=np.array([LON0]))
    df = errors_frame(es)
    assert "utc" not in df.columns and df["t_s"].tolist() == [3600.0]
    # an ErrorSet made without positions (older callers) still makes a frame: NaN columns
    bare = errors_frame(ErrorSet(np.array([1.0]), np.array([0.0]), np.array([1.0]), 1))
    assert math.isnan(bare["lat_deg"][0]) and math.isnan(bare["t_s"][0])


def test_errors_geojson_lines_from_truth_to_estimate() -> None:
    truth, fixes = _case()
    errors = compare(truth, {"SS33": fix_table(fixes)}, street="truth")
    gj = errors_geojson(errors)
    json.dumps(gj, allow_nan=False)  # valid JSON: no NaN anywhere
    feats = [f for f in gj["features"] if f["properties"]["method"] == "SS33"]
    assert [f["properties"]["index"] for f in feats] == list(range(len(OFFSETS_EN)))
    assert feats[1]["geometry"] is None and feats[1]["properties"]["horizontal_m"] is None
    (t_lon, t_lat), (e_lon, e_lat) = feats[2]["geometry"]["coordinates"]
    assert (t_lat, t_lon) == pytest.approx((LAT0, LON0)) and (e_lat, e_lon) == pytest.approx(_ll(*OFFSETS_EN[2]))
    assert feats[2]["properties"]["cross_m"] == pytest.approx(errors["SS33"].cross_m[2])
