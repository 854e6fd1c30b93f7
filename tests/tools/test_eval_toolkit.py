"""The evaluation toolkit's in-memory paths: fixes and truth rows as arrays, the conventional-fix
fallback, ``compare`` and the paper-style table (what ``shadowmatch demo`` and ``evaluate`` share)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.geodesy import enu_to_geodetic
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.obs.observations import utc_to_gps_millis
from shadowmatch.evaluation.metrics import ErrorSet, compare, error_stats
from shadowmatch.evaluation.simulation import TruthRow, walk_path
from shadowmatch.evaluation.tables import (
    FALLBACK_NOTE,
    NO_FALLBACK_NOTE,
    fix_table,
    read_fixes_csv,
    read_truth_csv,
    results_table,
    truth_from_rows,
    write_fixes_csv,
    write_truth_csv,
)
from tests.support.canyon import LAT0, LON0

T0 = datetime(2024, 5, 1, 2, 0, tzinfo=UTC)


def _ll(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
    return float(lat), float(lon)


def _rows(n: int) -> list[TruthRow]:
    """Truth at the origin, n epochs 1 s apart, a north–south street (axis 0°)."""
    return [TruthRow(T0 + timedelta(seconds=i), utc_to_gps_millis(T0 + timedelta(seconds=i)), LAT0, LON0, 1.5, 0.0, 0)
            for i in range(n)]


def _fixes(offsets_en: list[tuple[float, float] | None], init_en: tuple[float, float]) -> list[Fix]:
    """One fix per epoch at an east/north offset from the truth [m] (None: no fix), initial fix at ``init_en``."""
    ilat, ilon = _ll(*init_en)
    out = []
    for i, off in enumerate(offsets_en):
        utc = T0 + timedelta(seconds=i)
        if off is None:
            out.append(Fix(utc=utc, ok=False, reason="no candidates", scheme="ss33", init_lat_deg=ilat, init_lon_deg=ilon))
        else:
            lat, lon = _ll(*off)
            out.append(Fix(utc=utc, ok=True, lat_deg=lat, lon_deg=lon, scheme="ss33", init_lat_deg=ilat,
                           init_lon_deg=ilon))
    return out


def test_in_memory_tables_equal_the_csv_round_trip(tmp_path: Path) -> None:
    rows = _rows(4)
    fixes = _fixes([(1.0, 0.0), None, (0.0, 2.0), (3.0, 4.0)], (8.0, 0.0))
    write_fixes_csv(fixes, tmp_path / "f.csv")
    write_truth_csv(rows, tmp_path / "t.csv")
    a, b = fix_table(fixes), read_fixes_csv(tmp_path / "f.csv")
    for name in ("gps_millis", "lat_deg", "lon_deg", "init_lat_deg", "init_lon_deg", "street_azimuth_deg"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-8, equal_nan=True, err_msg=name)
    assert a.ok.tolist() == [True, False, True, True] and a.label == b.label == "ss33"
    ta, tb = truth_from_rows(rows), read_truth_csv(tmp_path / "t.csv")
    for name in ("t_s", "lat_deg", "lon_deg", "h_m", "street_azimuth_deg", "site", "side"):
        np.testing.assert_allclose(getattr(ta, name), getattr(tb, name), atol=1e-6, err_msg=name)


def test_fallback_counts_the_conventional_fix_and_says_so() -> None:
    truth = truth_from_rows(_rows(4))
    est = fix_table(_fixes([(1.0, 0.0), None, None, (-2.0, 0.0)], (8.0, 0.0)))
    ti = np.arange(4)
    axis = np.zeros(4)
    plain = error_stats(ErrorSet.compute(truth, ti, est.lat_deg, est.lon_deg, axis))
    assert plain["availability"] == 0.5 and plain["n_fallback"] == 0 and plain["with_fallback"] is False
    assert plain["cross"]["mean_abs_m"] == pytest.approx(1.5, abs=1e-3)  # only the two own fixes
    es = ErrorSet.compute(truth, ti, est.lat_deg, est.lon_deg, axis, fallback_lat=est.init_lat_deg,
                          fallback_lon=est.init_lon_deg)
    assert es.fallback is not None and es.fallback.tolist() == [False, True, True, False]
    s = error_stats(es)
    assert s["availability"] == 0.5 and s["n_fixes"] == 2 and s["n_fallback"] == 2 and s["with_fallback"]
    assert s["cross"]["mean_abs_m"] == pytest.approx((1 + 8 + 8 + 2) / 4, abs=1e-3)  # every epoch counted
    assert s["success_cross"]["le_2m"] == 0.5 and s["success_cross"]["le_5m"] == 0.5
    with pytest.raises(InputError, match="both"):
        ErrorSet.compute(truth, ti, est.lat_deg, est.lon_deg, axis, fallback_lat=est.init_lat_deg)

    res = {k: error_stats(v) for k, v in compare(truth, {"SS33": est}, street="truth", fallback=True).items()}
    assert list(res) == ["conventional", "SS33"]
    assert res["conventional"]["cross"]["mean_abs_m"] == pytest.approx(8.0, abs=1e-3)
    for key in ("n_fixes", "n_fallback", "availability", "success_cross"):
        assert res["SS33"][key] == s[key], key
    assert res["SS33"]["cross"]["rms_m"] == pytest.approx(s["cross"]["rms_m"], abs=1e-9)
    table = results_table(res, caption="Toy.")
    assert table.startswith("Toy. An epoch without") and "fell back to conventional [n]" in table
    assert " ".join(FALLBACK_NOTE.split()) in " ".join(table.split())
    row = next(ln for ln in table.splitlines() if ln.startswith("fell back"))
    assert row.split()[-2:] == ["0", "2"]
    md = results_table(res, caption="Toy.", markdown=True)
    assert "| metric | conventional | SS33 |" in md and "| \\|cross\\| ≤ 5 m (correct side) [%] | 0.0 | 50.0 |" in md  # pipes escaped
    no_fb = results_table({k: error_stats(v) for k, v in compare(truth, {"SS33": est}, street="truth").items()})
    assert " ".join(NO_FALLBACK_NOTE.split()) in " ".join(no_fb.split()) and "fell back" not in no_fb
    with pytest.raises(InputError):
        results_table({})


def test_walk_path_trim() -> None:
    a, b = _ll(0.0, 0.0), _ll(0.0, 100.0)
    pos, head = walk_path([a, b], 2.0, 5.0, trim_m=30.0)  # every 10 m from 30 m to 70 m
    assert len(pos) == 5 and all(abs(h) < 1e-6 or abs(h - 360.0) < 1e-6 for h in head)
    assert pos[0] == pytest.approx(_ll(0.0, 30.0), abs=1e-9) and pos[-1] == pytest.approx(_ll(0.0, 70.0), abs=1e-9)
    assert walk_path([a, b], 2.0, 5.0, trim_m=60.0) == ([], [])
