"""Android raw measurements on /v1/match and /v1/match/batch, the navigation store (named files, a watched
directory, the validity window per epoch) and /v1/nav."""

from __future__ import annotations

import json
import logging
import os
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from shadowmatch.core.errors import InputError
from shadowmatch.core.obs.rawgnss import pixel4_example
from shadowmatch.server.app import create_app
from shadowmatch.server.navstore import NavStore
from tests.conftest import require, shared_data_dir
from tests.support.navfile import gps_nav_text, write_gps_nav

from .test_app import call, epoch_json

BRDC = shared_data_dir() / "rinex" / "nav" / "brdc1350.20n"
DAY1 = datetime(2021, 5, 19, 2, 0, tzinfo=UTC)
DAY2 = datetime(2021, 5, 20, 2, 0, tzinfo=UTC)


def _raw(**clock: Any) -> dict[str, Any]:
    ex = pixel4_example()
    ex["clock"] = {**ex["clock"], **clock}
    return ex


# --- the store ---------------------------------------------------------------------------------------------

def test_store_reads_named_files_and_watches_directories(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    named = write_gps_nav(tmp_path / "named.nav", DAY1, prns=(1, 2))
    watched = tmp_path / "incoming"
    watched.mkdir()
    store = NavStore([named, watched], rescan_s=3600.0)
    assert [f.name for f in store.files()] == ["named.nav"] and store.nav() is not None
    write_gps_nav(watched / "day2.nav", DAY2, prns=(3,))
    (watched / "partial.nav").write_text("     3.04           N: GNSS NAV DATA    G: GPS              RINEX VERSION / TY")
    assert len(store.files()) == 1  # not due yet
    with caplog.at_level(logging.WARNING, logger="shadowmatch.server"):
        store.refresh()
    assert sorted(f.name for f in store.files()) == ["day2.nav", "named.nav"]
    assert "partial.nav left out" in caplog.text
    nav = store.nav()
    assert nav is not None and sorted(nav.kepler["G"]["prn"].tolist()) == [1.0, 2.0, 3.0]
    (watched / "day2.nav").unlink()
    store.refresh()
    assert [f.name for f in store.files()] == ["named.nav"]
    assert store.nav() is not None and sorted(store.nav().kepler["G"]["prn"].tolist()) == [1.0, 2.0]  # type: ignore[union-attr]


def test_store_refuses_bad_paths_and_bounds_the_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        NavStore([tmp_path / "nope"])
    bad = tmp_path / "bad.nav"
    bad.write_text("hello\n")
    with pytest.raises(InputError, match="cannot be used"):
        NavStore([bad])
    d = tmp_path / "many"
    d.mkdir()
    for k in range(5):
        p = write_gps_nav(d / f"f{k}.nav", DAY1, prns=(k + 1,))
        os.utime(p, (time.time() + k, time.time() + k))
    store = NavStore([d], max_files=2)
    assert sorted(f.name for f in store.files()) == ["f3.nav", "f4.nav"]  # the newest two
    assert NavStore([]).nav() is None and not NavStore([]).enabled


# --- the routes --------------------------------------------------------------------------------------------

def test_raw_without_navigation_data_or_with_the_wrong_day_is_a_422(make_settings: Any, tmp_path: Path) -> None:
    app = create_app(make_settings())
    r = call(app, "POST", "/v1/match", json={"raw": _raw()})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "raw"
    assert "holds none" in r.json()["errors"][0]["message"] and "nav_rinex" in r.json()["errors"][0]["message"]
    other = create_app(make_settings(nav=[str(write_gps_nav(tmp_path / "d.nav", DAY1))]))
    r = call(other, "POST", "/v1/match", json={"raw": _raw()})
    assert r.status_code == 422
    d = r.json()["errors"][0]
    assert d["field"] == "raw" and "no valid broadcast ephemeris covers this epoch (2020-05-14T22:10:45Z)" in d["message"]
    assert "0 of its 29 signals" in d["message"] and "2021-05-19" in d["message"]
    # batch: each uncovered epoch named by its index
    r = call(other, "POST", "/v1/match/batch", json={"raw_epochs": [_raw(), _raw()]})
    assert r.status_code == 422 and [x["field"] for x in r.json()["errors"]] == ["raw_epochs[0]", "raw_epochs[1]"]


def test_request_shapes_are_checked(make_settings: Any, tmp_path: Path) -> None:
    app = create_app(make_settings(max_satellites=10, max_nav_request_bytes=1000))
    for body, field, needle in [
        ({"epoch": epoch_json(), "raw": _raw()}, "body", "exactly one of 'epoch'"),
        ({}, "body", "exactly one of 'epoch'"),
        ({"epoch": epoch_json(), "nav_rinex": "x"}, "body", "'nav_rinex' goes with 'raw'"),
        ({"raw": _raw(FullBiasNanos=1)}, "raw.clock.FullBiasNanos", "must be < 0"),
        ({"raw": {**_raw(), "measurements": []}}, "raw.measurements", "at least 1"),
        ({"raw": _raw()}, "raw.measurements", "at most 10 measurements"),
    ]:
        r = call(app, "POST", "/v1/match", json=body)
        assert r.status_code == 422, body
        det = r.json()["errors"][0]
        assert det["field"] == field and needle in det["message"], det
    ok = create_app(make_settings(max_nav_request_bytes=1000))
    r = call(ok, "POST", "/v1/match", json={"raw": _raw(), "nav_rinex": gps_nav_text(DAY1)})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "nav_rinex"
    assert "at most 1000 bytes" in r.json()["errors"][0]["message"]
    r = call(create_app(make_settings()), "POST", "/v1/match", json={"raw": _raw(), "nav_rinex": "not rinex"})
    assert r.status_code == 422 and "not a usable RINEX navigation file" in r.json()["errors"][0]["message"]
    r = call(app, "POST", "/v1/match/batch", json={"epochs": [epoch_json()], "raw_epochs": [_raw()]})
    assert r.status_code == 422 and "exactly one of 'epochs'" in r.json()["errors"][0]["message"]


@pytest.mark.shared_data
def test_raw_epoch_is_matched_with_the_servers_or_the_requests_navigation_data(make_settings: Any) -> None:
    """The Pixel 4's epoch (Mountain View; the test archive is in Hong Kong): 200, the conventional fix (our SPP
    fix of the phone) flagged outside the archive's coverage — from the server's nav or the request's."""
    brdc = require(BRDC)
    for app, extra in ((create_app(make_settings(nav=[str(brdc)])), {}),
                       (create_app(make_settings()), {"nav_rinex": brdc.read_text(encoding="latin-1")})):
        r = call(app, "POST", "/v1/match", json={"raw": _raw(), **extra})
        assert r.status_code == 200, r.text[:300]
        f = r.json()
        assert f["ok"] is True and f["quality"] == "conventional" and "coverage" in f["reason"]
        assert (f["lat_deg"], f["lon_deg"]) == (f["init_lat_deg"], f["init_lon_deg"])
        assert abs(f["init_lat_deg"] - 37.42358) < 2e-4 and abs(f["init_lon_deg"] + 122.09413) < 2e-4
    # a batch with a time window: the epoch is inside one and outside the other
    app = create_app(make_settings(nav=[str(brdc)]))
    for window, n in (({"start_utc": "2020-05-14T22:00:00Z"}, 1), ({"end_utc": "2020-05-14T22:00:00Z"}, 0)):
        r = call(app, "POST", "/v1/match/batch", json={"raw_epochs": [_raw()], **window})
        assert r.status_code == 200 and r.json()["n_epochs"] == n


def test_nav_routes_list_and_serve_the_files(make_settings: Any, tmp_path: Path) -> None:
    p = write_gps_nav(tmp_path / "day1.nav", DAY1)
    app = create_app(make_settings(nav=[str(p)]))
    r = call(app, "GET", "/v1/nav")
    assert r.status_code == 200
    body = r.json()
    assert [f["name"] for f in body["files"]] == ["day1.nav"] and body["files"][0]["systems"] == "G"
    assert body["files"][0]["url"].endswith("/v1/nav/day1.nav") and "GPS ephemerides" in body["coverage"]
    f = call(app, "GET", "/v1/nav/day1.nav")
    assert f.status_code == 200 and f.content == p.read_bytes()
    assert call(app, "GET", "/v1/nav/day1.nav", headers={"If-None-Match": f.headers["etag"]}).status_code == 304
    r = call(app, "GET", "/v1/nav/../settings.py")
    assert r.status_code == 404
    empty = call(create_app(make_settings()), "GET", "/v1/nav").json()
    assert empty["files"] == [] and "start the server with --nav" in empty["coverage"]
    assert json.loads(json.dumps(empty)) == empty


def test_openapi_example_of_a_raw_epoch_is_a_real_pixel_epoch(make_settings: Any) -> None:
    spec = call(create_app(make_settings()), "GET", "/openapi.json").json()
    raw = spec["components"]["schemas"]["RawEpoch"]
    (ex,) = raw["examples"]
    assert ex["clock"]["FullBiasNanos"] == -1273508372192433379 and len(ex["measurements"]) == 29
    assert {"GnssClock", "GnssMeasurement"} <= set(spec["components"]["schemas"])
    assert "TimeNanos" in spec["components"]["schemas"]["GnssClock"]["properties"]
