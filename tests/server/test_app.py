"""Unit tests of the app through ``httpx.ASGITransport`` (no sockets)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.server.app import create_app
from shadowmatch.server.errors import EXCEPTION_STATUS, status_of
from shadowmatch.server.settings import Settings, parse_archive_spec

from .conftest import CENTER_LAT_DEG, CENTER_LON_DEG, make_test_archive


def call(app: Any, method: str, url: str, **kw: Any) -> httpx.Response:
    async def go() -> httpx.Response:
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://test") as c:
            return await c.request(method, url, **kw)

    return asyncio.run(go())


def epoch_json(n_sat: int = 12, **over: Any) -> dict[str, Any]:
    sats = [
        {"constellation": "G", "prn": i + 1, "az_deg": (i * 37.0) % 360, "el_deg": 10.0 + (i * 7) % 70,
         "cn0_dbhz": 30.0 + i % 20, "tracked": i % 3 != 0}
        for i in range(n_sat)
    ]
    e: dict[str, Any] = {"utc": "2021-05-19T02:30:00Z", "satellites": sats,
                         "fix": {"lat_deg": CENTER_LAT_DEG, "lon_deg": CENTER_LON_DEG, "accuracy_m": 10.0}}
    e.update(over)
    return e


@pytest.fixture
def app(make_settings: Any) -> Any:
    return create_app(make_settings())


@pytest.fixture
def tiles(archive_path: Path) -> list[TileId]:
    with ArchiveReader(archive_path) as r:
        return r.tile_ids()


# --- settings and the error map ----------------------------------------------------------------------


def test_archive_specs_and_env(monkeypatch: pytest.MonkeyPatch, archive_path: Path) -> None:
    assert parse_archive_spec("/data/hk-tst.pmtiles") == ("hk-tst", Path("/data/hk-tst.pmtiles"))
    assert parse_archive_spec("hk=/data/x.pmtiles") == ("hk", Path("/data/x.pmtiles"))
    assert parse_archive_spec("x=/data/a=b.pmtiles") == ("x", Path("/data/a=b.pmtiles"))
    with pytest.raises(ValueError, match="file stem"):
        parse_archive_spec("/data/a=b.pmtiles")  # a stem that is no valid id: name it
    with pytest.raises(ValueError, match="dataset id"):
        parse_archive_spec("bad id=/x.pmtiles")
    monkeypatch.setenv("SHADOWMATCH_ARCHIVES", f"a={archive_path},b={archive_path}")
    monkeypatch.setenv("SHADOWMATCH_API_KEYS", '["k1", "k2"]')
    monkeypatch.setenv("SHADOWMATCH_MAX_SATELLITES", "50")
    s = Settings()
    assert [a.id for a in s.archive_specs()] == ["a", "b"]
    assert s.key_bytes() == [b"k1", b"k2"]
    assert s.max_satellites == 50
    assert "k1" not in repr(s)  # keys are secrets
    monkeypatch.setenv("SHADOWMATCH_ARCHIVES", f"{archive_path},{archive_path}")
    with pytest.raises(ValueError, match="used by both"):
        Settings()


def test_exception_map_walks_the_mro() -> None:
    from shadowmatch.core.errors import ChecksumError, GeodesyError, ObservationError, ShadowMatchError
    from shadowmatch.server.errors import DatasetNotFoundError, FieldError, RateLimitedError

    assert status_of(GeodesyError("x")) == (400, "bad_request")
    assert status_of(ObservationError("x")) == (422, "unprocessable")
    assert status_of(FieldError.one("a", "b")) == (422, "validation_error")
    assert status_of(DatasetNotFoundError("x")) == (404, "not_found")
    assert status_of(RateLimitedError("x", 3)) == (429, "rate_limited")
    assert status_of(ChecksumError("x")) == (503, "archive_corrupt")
    assert status_of(RuntimeError("x")) == (500, "internal_error")
    assert all(issubclass(c, ShadowMatchError) for c in EXCEPTION_STATUS)


# --- datasets, TileJSON, tiles, manifest ---------------------------------------------------------------


def test_datasets_and_tilejson(app: Any) -> None:
    r = call(app, "GET", "/v1/datasets")
    assert r.status_code == 200
    (d,) = r.json()["datasets"]
    assert d["id"] == "street" and d["n_tiles"] == 4 and d["build_id"] == "test-0001"
    tj = call(app, "GET", "/v1/datasets/street").json()
    assert tj["tilejson"] == "3.0.0"
    assert tj["tiles"] == ["http://test/v1/datasets/street/tiles/{z}/{x}/{y}?v=test-0001"]
    assert tj["minzoom"] == tj["maxzoom"] == 19
    for k in ("grid_spacing_m", "points_per_side", "n_az", "quantisation", "format_version", "build_id"):
        assert k in tj
    assert tj["points_per_side"] == 8 and tj["n_az"] == 36 and tj["format_version"] == 1
    assert len(tj["bounds"]) == 4 and len(tj["center"]) == 3
    r = call(app, "GET", "/v1/datasets/nope")
    assert r.status_code == 404 and r.json()["error"] == "not_found" and "street" in r.json()["message"]


def test_public_url_goes_into_links(make_settings: Any) -> None:
    app = create_app(make_settings(public_url="https://cdn.example.org/sm/"))
    tj = call(app, "GET", "/v1/datasets/street").json()
    assert tj["tiles"][0].startswith("https://cdn.example.org/sm/v1/datasets/street/tiles/")


def test_tile_bytes_etag_and_304(app: Any, archive_path: Path, tiles: list[TileId]) -> None:
    t = tiles[0]
    with ArchiveReader(archive_path) as r:
        payload = bytes(r.get_payload(t) or b"")
    res = call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}")
    assert res.status_code == 200
    assert res.content == payload
    assert res.headers["etag"] == etag_of(payload)
    assert res.headers["content-type"] == "application/vnd.shadowmatch.tile"
    assert res.headers["cache-control"] == "public, max-age=86400, immutable"
    assert "content-encoding" not in res.headers
    # a client that accepts gzip still gets the stored bytes, uncompressed by us
    res_gz = call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in res_gz.headers and res_gz.content == payload
    etag = res.headers["etag"]
    for inm in (etag, f'"other", {etag}', f"W/{etag}", "*"):
        r304 = call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", headers={"If-None-Match": inm})
        assert r304.status_code == 304, inm
        assert r304.content == b"" and r304.headers["etag"] == etag
    r200 = call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}", headers={"If-None-Match": '"x"'})
    assert r200.status_code == 200


def test_missing_tile_and_bad_coordinates(app: Any, tiles: list[TileId]) -> None:
    t = tiles[0]
    r = call(app, "GET", f"/v1/datasets/street/tiles/19/{t.x + 100}/{t.y}")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    assert r.json()["error"] == "not_found" and "no tile" in r.json()["message"]
    r = call(app, "GET", f"/v1/datasets/street/tiles/18/{t.x // 2}/{t.y // 2}")
    assert r.status_code == 404 and "zoom 19" in r.json()["message"]
    r = call(app, "GET", "/v1/datasets/street/tiles/3/8/0")
    assert r.status_code == 400 and "[0, 7]" in r.json()["message"]
    r = call(app, "GET", "/v1/datasets/street/tiles/31/0/0")
    assert r.status_code == 422
    assert r.json()["errors"][0]["field"] == "path.z" and "30" in r.json()["errors"][0]["message"]
    r = call(app, "GET", "/v1/datasets/street/tiles/19/-1/0")
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "path.x"


def test_manifest_and_cap(app: Any, make_settings: Any, archive_path: Path) -> None:
    with ArchiveReader(archive_path) as r:
        b = r.metadata["bounds"]
        sizes = {t: len(r.get_payload(t) or b"") for t in r.tile_ids()}
    bbox = f"{b[0] + 1e-6},{b[1] + 1e-6},{b[2] - 1e-6},{b[3] - 1e-6}"
    m = call(app, "GET", f"/v1/datasets/street/tiles?bbox={bbox}").json()
    assert m["n_tiles"] == 4 and m["n_covered"] == 4
    assert m["total_bytes"] == sum(sizes.values())
    for t in m["tiles"]:
        assert t["size_bytes"] == sizes[TileId(t["z"], t["x"], t["y"])]
        assert t["url"].endswith(f"/tiles/{t['z']}/{t['x']}/{t['y']}?v=test-0001")
        tile = call(app, "GET", t["url"].removeprefix("http://test"))
        assert tile.headers["etag"] == t["etag"]
    small = create_app(make_settings(max_manifest_tiles=3))
    r = call(small, "GET", f"/v1/datasets/street/tiles?bbox={bbox}")
    assert r.status_code == 400
    assert "covers 4 tiles, more than the limit of 3" in r.json()["message"]
    # a bbox outside the archive: covered tiles, none held
    m2 = call(app, "GET", "/v1/datasets/street/tiles?bbox=10,10,10.0001,10.0001").json()
    assert m2["n_tiles"] == 0 and m2["total_bytes"] == 0 and m2["n_covered"] >= 1


@pytest.mark.parametrize("bbox, needle", [
    ("1,2,3", "four"), ("a,b,c,d", "comma-separated"), ("nan,1,2,3", "NaN"), ("1,2,inf,3", "NaN"),
    ("10,10,9,11", "min_lon"), ("0,-89,1,-88", "85.05"), ("200,0,201,1", "longitude"), ("", "four"),
])
def test_bad_bbox_names_the_field(app: Any, bbox: str, needle: str) -> None:
    r = call(app, "GET", "/v1/datasets/street/tiles", params={"bbox": bbox})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["errors"][0]["field"] == "query.bbox"
    assert needle in body["errors"][0]["message"]


def test_missing_bbox(app: Any) -> None:
    r = call(app, "GET", "/v1/datasets/street/tiles")
    assert r.status_code == 422 and r.json()["errors"] == [{"field": "query.bbox", "message": "is required"}]


def test_path_traversal_never_reaches_files(app: Any, archive_path: Path) -> None:
    other = archive_path.parent / "secret.pmtiles"
    make_test_archive(other, build_id="secret")
    for ds in ("secret", "..", "%2e%2e", "..%2Fsecret", str(other), "street%2F..%2Fsecret", "street.pmtiles"):
        r = call(app, "GET", f"/v1/datasets/{ds}/tiles/19/0/0")
        assert r.status_code in (404, 422), (ds, r.status_code)
        r = call(app, "GET", f"/v1/datasets/{ds}")
        assert r.status_code in (404, 422), (ds, r.status_code)
        assert "secret" not in r.headers.get("etag", "")
    r = call(app, "GET", "/v1/datasets/street/tiles/19/../../../etc/passwd")
    assert r.status_code in (404, 422)


# --- validation of /match ---------------------------------------------------------------------------


def test_match_one_epoch(fine_archive_path: Path) -> None:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}"], access_log=False))
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(), "config": {"radius_m": 20}})
    assert r.status_code == 200, r.text
    fix = r.json()
    assert fix["ok"] is True and fix["n_candidates"] > 0 and fix["n_satellites"] > 0
    assert abs(fix["lat_deg"] - CENTER_LAT_DEG) < 3e-4 and abs(fix["lon_deg"] - CENTER_LON_DEG) < 3e-4
    # the same as the core gives, with the core's default scheme
    from shadowmatch.core.match.matching import MatchConfig, match_epoch

    assert fix["scheme"] == MatchConfig().scoring.scheme
    from shadowmatch.core.obs.observations import Epoch

    with ArchiveReader(fine_archive_path) as rd:
        core = match_epoch(Epoch.model_validate(epoch_json()), rd, MatchConfig(radius_m=20))
    assert core.lat_deg == pytest.approx(fix["lat_deg"]) and core.n_candidates == fix["n_candidates"]
    # no initial fix: a Fix with ok false, not an HTTP error
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(fix=None)})
    assert r.status_code == 200 and r.json()["ok"] is False and r.json()["reason"]


def test_match_is_the_same_from_a_format_3_archive(tmp_path: Path, fine_archive_path: Path) -> None:
    """The same tiles in tile format 3 (docs/tile-format.md §9): its metadata and tiles are served, and /v1/match
    gives the same fix to the last digit (the boundaries are the same runs)."""
    v3 = make_test_archive(tmp_path / "fine3.pmtiles", points_per_side=32, n_az=72, build_id="fine-0003", seed=3,
                           tile_format=3)
    app = create_app(Settings(archives=[f"fine={fine_archive_path}", f"fine3={v3}"], access_log=False))
    assert call(app, "GET", "/v1/datasets/fine3").json()["format_version"] == 3
    with ArchiveReader(v3) as rd:
        t = rd.tile_ids()[0]
    r = call(app, "GET", f"/v1/datasets/fine3/tiles/{t.z}/{t.x}/{t.y}")
    assert r.status_code == 200 and r.content[4:6] == b"\x03\x00"
    fixes = [call(app, "POST", "/v1/match", json={"epoch": epoch_json(), "config": {"radius_m": 20}, "dataset": ds})
             for ds in ("fine", "fine3")]
    assert all(f.status_code == 200 for f in fixes), [f.text for f in fixes]
    a, b = (f.json() for f in fixes)
    assert a["ok"] and {k: v for k, v in a.items() if k != "dataset"} == {k: v for k, v in b.items() if k != "dataset"}


@pytest.mark.parametrize("mutate, field, needle", [
    (lambda e: e["satellites"][3].update(az_deg=360.0), "epoch.satellites[3].az_deg", "< 360"),
    (lambda e: e["satellites"][0].update(el_deg=-91), "epoch.satellites[0].el_deg", "≥ -90"),
    (lambda e: e["satellites"][1].update(el_deg=90.5), "epoch.satellites[1].el_deg", "≤ 90"),
    (lambda e: e["satellites"][2].update(cn0_dbhz=71), "epoch.satellites[2].cn0_dbhz", "≤ 70"),
    (lambda e: e["satellites"][2].update(cn0_dbhz=-1), "epoch.satellites[2].cn0_dbhz", "≥ 0"),
    (lambda e: e["fix"].update(lat_deg=91), "epoch.fix.lat_deg", "≤ 90"),
    (lambda e: e["satellites"][0].update(prn=0), "epoch.satellites[0].prn", "≥ 1"),
    (lambda e: e["satellites"][0].pop("tracked"), "epoch.satellites[0].tracked", "required"),
    (lambda e: e.update(bogus=1), "epoch.bogus", "not a known field"),
    (lambda e: e.update(utc="yesterday"), "epoch.utc", "datetime"),
])
def test_match_validation_names_field_and_range(app: Any, mutate: Any, field: str, needle: str) -> None:
    e = epoch_json()
    mutate(e)
    r = call(app, "POST", "/v1/match", json={"epoch": e})
    assert r.status_code == 422, r.text
    body = r.json()
    assert body["error"] == "validation_error"
    fields = {d["field"]: d["message"] for d in body["errors"]}
    assert field in fields, fields
    assert needle in fields[field]
    assert field in body["message"]


@pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_rejected(app: Any, literal: str) -> None:
    e = epoch_json()
    text = json.dumps({"epoch": e}).replace('"az_deg": 0.0', f'"az_deg": {literal}', 1)
    assert literal in text
    r = call(app, "POST", "/v1/match", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["field"] == "epoch.satellites[0].az_deg"
    text = json.dumps({"epoch": e}).replace(f'"lat_deg": {CENTER_LAT_DEG}', f'"lat_deg": {literal}')
    r = call(app, "POST", "/v1/match", content=text, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "epoch.fix.lat_deg"


def test_satellite_and_batch_caps(app: Any, make_settings: Any) -> None:
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(201)})
    assert r.status_code == 422
    assert r.json()["errors"] == [{"field": "epoch.satellites", "message": "at most 200 satellites per epoch, got 201"}]
    small = create_app(make_settings(max_batch_epochs=3))
    r = call(small, "POST", "/v1/match/batch", json={"epochs": [epoch_json(4)] * 4})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "epochs"
    assert "at most 3 epochs" in r.json()["errors"][0]["message"]
    r = call(small, "POST", "/v1/match/batch", json={"epochs": [epoch_json(4), epoch_json(201)]})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "epochs[1].satellites"


def test_config_overrides_validated(app: Any) -> None:
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(), "config": {"radius_m": 0.5, "nope": 1}})
    assert r.status_code == 422
    fields = {d["field"]: d["message"] for d in r.json()["errors"]}
    assert "≥ 1" in fields["config.search.radius_m"] and "config.nope" in fields
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(), "config": {"max_tiles": 4096}})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "config.search.max_tiles"
    assert "≤ 64" in r.json()["errors"][0]["message"]


def test_small_tile_cache_lowers_the_default_max_tiles(make_settings: Any) -> None:
    from shadowmatch.server.routes_match import build_config

    app = create_app(make_settings(cache_tiles=8))
    st = app.state.shadowmatch
    assert build_config(st, None).search.max_tiles == 8
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json()})
    assert r.status_code == 200, r.text
    r = call(app, "POST", "/v1/match", json={"epoch": epoch_json(), "config": {"max_tiles": 9}})
    assert r.status_code == 422 and "≤ 8" in r.json()["errors"][0]["message"]


def test_dataset_choice(make_settings: Any, archive_path: Path) -> None:
    two = create_app(make_settings(archives=[f"a={archive_path}", f"b={archive_path}"]))
    r = call(two, "POST", "/v1/match", json={"epoch": epoch_json()})
    assert r.status_code == 400 and "name the dataset" in r.json()["message"]
    r = call(two, "POST", "/v1/match?dataset=a", json={"epoch": epoch_json(), "dataset": "b"})
    assert r.status_code == 400 and "different" in r.json()["message"]
    r = call(two, "POST", "/v1/match?dataset=zz", json={"epoch": epoch_json()})
    assert r.status_code == 404
    r = call(two, "POST", "/v1/match?dataset=a", json={"epoch": epoch_json()})
    assert r.status_code == 200


def test_batch_json_window_and_filter(fine_archive_path: Path) -> None:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}"], access_log=False))
    eps = [epoch_json(utc=f"2021-05-19T02:30:0{i}Z") for i in range(5)]
    r = call(app, "POST", "/v1/match/batch", json={"epochs": eps, "start_utc": "2021-05-19T02:30:01Z",
                                                  "end_utc": "2021-05-19T02:30:03Z"})
    assert r.status_code == 200, r.text
    b = r.json()
    assert b["n_epochs"] == 3 and b["dataset"] == "fine" and b["nmea_stats"] is None
    assert [f["utc"] for f in b["fixes"]] == [f"2021-05-19T02:30:0{i}Z" for i in (1, 2, 3)]
    assert b["n_ok"] == 3
    r = call(app, "POST", "/v1/match/batch", json={"epochs": eps, "config": {"filter": "grid"}})
    assert r.status_code == 200 and all(f["filter"] == "grid" for f in r.json()["fixes"])
    r = call(app, "POST", "/v1/match/batch", json={"epochs": eps, "start_utc": "2021-05-19T03:00:00Z",
                                                  "end_utc": "2021-05-19T02:00:00Z"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "start_utc"
    r = call(app, "POST", "/v1/match/batch", json={"epochs": [{"utc": "2021-05-19T02:30:00Z",
                                                              "satellites": [{"az_deg": 1}]}]})
    assert r.status_code == 422
    assert any(d["field"] == "epochs[0].satellites[0].constellation" for d in r.json()["errors"])


def _nmea(sentence: str) -> str:
    c = 0
    for ch in sentence:
        c ^= ord(ch)
    return f"${sentence}*{c:02X}"


def nmea_log(n_epochs: int = 3) -> str:
    """A small NMEA log: GGA + RMC + GSV per second around the test street."""
    lines = []
    for i in range(n_epochs):
        t = f"0230{i:02d}.00"
        lines.append(_nmea(f"GPGGA,{t},2217.8500,N,11410.3200,E,1,08,1.0,5.0,M,2.0,M,,"))
        lines.append(_nmea(f"GPRMC,{t},A,2217.8500,N,11410.3200,E,0.0,0.0,190521,,,A"))
        sats = [(1, 45, 120, 42), (5, 30, 200, 35), (9, 60, 300, 40), (12, 20, 30, ""),
                (15, 70, 90, 45), (17, 15, 250, 28), (20, 40, 10, 38), (23, 25, 160, "")]
        for k in range(2):
            chunk = sats[4 * k: 4 * k + 4]
            body = ",".join(f"{p:02d},{el:02d},{az:03d},{sn}" for p, el, az, sn in chunk)
            lines.append(_nmea(f"GPGSV,2,{k + 1},08,{body}"))
    return "\r\n".join(lines) + "\r\n"


def test_batch_nmea_body(fine_archive_path: Path) -> None:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}"], access_log=False))
    text = nmea_log(3) + "garbage line\n"
    r = call(app, "POST", "/v1/match/batch", content=text, headers={"content-type": "text/plain; charset=utf-8"})
    assert r.status_code == 200, r.text
    b = r.json()
    assert b["n_epochs"] == 3 and b["nmea_stats"]["epochs"] == 3
    assert b["nmea_stats"]["skipped"]
    assert all(f["init_lat_deg"] == pytest.approx(22.2975, abs=1e-4) for f in b["fixes"])
    r = call(app, "POST", "/v1/match/batch?end_utc=2021-05-19T02:30:01Z&config=%7B%22radius_m%22%3A%2010%7D",
             content=text, headers={"content-type": "text/plain"})
    assert r.status_code == 200 and r.json()["n_epochs"] == 2
    r = call(app, "POST", "/v1/match/batch?config=%7B%22radius_m%22%3A%200%7D", content=text,
             headers={"content-type": "text/plain"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "query.config.search.radius_m"
    r = call(app, "POST", "/v1/match/batch", content="not nmea", headers={"content-type": "text/plain"})
    assert r.status_code == 422 and r.json()["error"] == "unprocessable"
    r = call(app, "POST", "/v1/match/batch", content=b"\x89PNG", headers={"content-type": "image/png"})
    assert r.status_code == 415
    r = call(app, "POST", "/v1/match/batch", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "body"


# --- limits, security, metrics, request ids ----------------------------------------------------------


def test_body_too_large(make_settings: Any) -> None:
    app = create_app(make_settings(max_body_bytes=2048))
    big = {"epoch": epoch_json(60)}
    assert len(json.dumps(big)) > 2048
    r = call(app, "POST", "/v1/match", json=big)
    assert r.status_code == 413 and r.json()["error"] == "payload_too_large"

    # no Content-Length (chunked): counted as it arrives
    async def chunks():  # type: ignore[no-untyped-def]
        for _ in range(10):
            yield b" " * 500

    r = call(app, "POST", "/v1/match", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_api_keys(make_settings: Any) -> None:
    app = create_app(make_settings(api_keys=["s3cret-key", "other-key"]))
    r = call(app, "GET", "/v1/datasets")
    assert r.status_code == 401 and r.json()["error"] == "unauthorized"
    assert "X-API-Key" in r.headers["www-authenticate"]
    r = call(app, "GET", "/v1/datasets", headers={"X-API-Key": "wrong"})
    assert r.status_code == 403 and r.json()["error"] == "forbidden"
    assert "wrong" not in r.text
    for k in ("s3cret-key", "other-key"):
        assert call(app, "GET", "/v1/datasets", headers={"X-API-Key": k}).status_code == 200
    assert call(app, "POST", "/v1/match", json={"epoch": epoch_json()}).status_code == 401
    # health and metrics need no key
    assert call(app, "GET", "/healthz").status_code == 200
    assert call(app, "GET", "/readyz").status_code == 200
    assert call(app, "GET", "/metrics").status_code == 200


def test_token_bucket_with_a_fake_clock() -> None:
    from shadowmatch.server.errors import RateLimitedError
    from shadowmatch.server.security import TokenBucketLimiter

    now = [100.0]
    lim = TokenBucketLimiter(2.0, 3, clock=lambda: now[0])
    for _ in range(3):
        lim.take("a")
    with pytest.raises(RateLimitedError) as ei:
        lim.take("a")
    assert ei.value.retry_after_s == 1
    lim.take("b")  # another caller has its own bucket
    now[0] += 0.5  # one token back
    lim.take("a")
    with pytest.raises(RateLimitedError):
        lim.take("a")
    now[0] += 100
    for _ in range(3):
        lim.take("a")  # refilled, capped at the burst
    with pytest.raises(RateLimitedError):
        lim.take("a")
    slow = TokenBucketLimiter(0.1, 1, clock=lambda: now[0])
    slow.take("x")
    with pytest.raises(RateLimitedError) as ei:
        slow.take("x")
    assert ei.value.retry_after_s == 10


def test_rate_limit_429(make_settings: Any) -> None:
    app = create_app(make_settings(api_keys=["k1", "k2"], rate_limit_per_s=0.01, rate_limit_burst=2))
    h1 = {"X-API-Key": "k1"}
    assert [call(app, "GET", "/v1/datasets", headers=h1).status_code for _ in range(2)] == [200, 200]
    r = call(app, "GET", "/v1/datasets", headers=h1)
    assert r.status_code == 429 and r.json()["error"] == "rate_limited"
    assert int(r.headers["retry-after"]) >= 1
    assert call(app, "GET", "/v1/datasets", headers={"X-API-Key": "k2"}).status_code == 200
    m = call(app, "GET", "/metrics").text
    assert "shadowmatch_rate_limited_total 1.0" in m


def test_metrics_and_request_ids(app: Any, tiles: list[TileId]) -> None:
    t = tiles[0]
    call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}")
    call(app, "GET", "/v1/datasets/street/tiles/19/1/1")
    r = call(app, "GET", "/v1/datasets", headers={"X-Request-ID": "client-id-42"})
    assert r.headers["x-request-id"] == "client-id-42"
    r = call(app, "GET", "/v1/datasets", headers={"X-Request-ID": "bad id with spaces"})
    assert r.headers["x-request-id"] != "bad id with spaces" and len(r.headers["x-request-id"]) == 16
    r = call(app, "GET", "/v1/datasets/nope")
    assert r.json()["request_id"] == r.headers["x-request-id"]
    m = call(app, "GET", "/metrics")
    assert m.headers["content-type"].startswith("text/plain")
    text = m.text
    assert 'shadowmatch_tiles_served_total{dataset="street",result="200"} 1.0' in text
    assert 'shadowmatch_tiles_served_total{dataset="street",result="404"} 1.0' in text
    assert ('shadowmatch_http_requests_total{method="GET",route="/v1/datasets/{dataset}/tiles/{z}/{x}/{y}",'
            'status="200"} 1.0') in text
    assert "shadowmatch_http_request_duration_seconds_bucket" in text
    assert 'shadowmatch_tile_cache_hits_total{dataset="street"}' in text
    # two apps in one process keep separate registries
    app2 = create_app(Settings(archives=[], access_log=False))
    assert "street" not in call(app2, "GET", "/metrics").text


def test_match_metrics_and_cache(fine_archive_path: Path) -> None:
    app = create_app(Settings(archives=[f"fine={fine_archive_path}"], access_log=False))
    for _ in range(3):
        assert call(app, "POST", "/v1/match", json={"epoch": epoch_json()}).status_code == 200
    text = call(app, "GET", "/metrics").text
    assert 'shadowmatch_match_duration_seconds_count{endpoint="single"} 3.0' in text
    assert 'shadowmatch_match_epochs_total{outcome="ok"} 3.0' in text
    hits = [ln for ln in text.splitlines() if ln.startswith("shadowmatch_tile_cache_hits_total")]
    misses = [ln for ln in text.splitlines() if ln.startswith("shadowmatch_tile_cache_misses_total")]
    assert float(misses[0].split()[-1]) <= 4  # each tile decoded once
    assert float(hits[0].split()[-1]) >= 1


def test_access_log_has_request_id_and_no_key(make_settings: Any, caplog: pytest.LogCaptureFixture) -> None:
    import logging

    app = create_app(make_settings(api_keys=["top-secret-key"], access_log=True))
    with caplog.at_level(logging.INFO, logger="shadowmatch.server.access"):
        call(app, "GET", "/v1/datasets", headers={"X-API-Key": "top-secret-key", "X-Request-ID": "rid-1"})
        call(app, "GET", "/v1/datasets", headers={"X-API-Key": "top-secret-wrong"})
    recs = [r for r in caplog.records if r.name == "shadowmatch.server.access"]
    assert len(recs) == 2
    assert recs[0].request_id == "rid-1" and recs[0].status == 200  # type: ignore[attr-defined]
    assert recs[0].route == "/v1/datasets"  # type: ignore[attr-defined]
    assert "top-secret" not in caplog.text


def test_cors(make_settings: Any) -> None:
    app = create_app(make_settings(cors_origins=["https://app.example.org"]))
    r = call(app, "OPTIONS", "/v1/datasets", headers={"Origin": "https://app.example.org",
                                                      "Access-Control-Request-Method": "GET"})
    assert r.status_code == 200
    assert r.headers["access-control-allow-origin"] == "https://app.example.org"
    r = call(app, "GET", "/v1/datasets", headers={"Origin": "https://app.example.org"})
    assert "etag" in r.headers["access-control-expose-headers"].lower()


def _corrupt_copy(src: Path, dst: Path) -> None:
    data = bytearray(src.read_bytes())
    with ArchiveReader(src) as r:
        t = r.tile_ids()[1]
        payload = bytes(r.get_payload(t) or b"")
    i = bytes(data).find(payload)
    assert i > 0
    data[i + len(payload) // 2] ^= 0xFF
    dst.write_bytes(bytes(data))


def test_readyz_verification(tmp_path: Path, archive_path: Path) -> None:
    bad = tmp_path / "bad.pmtiles"
    _corrupt_copy(archive_path, bad)
    app = create_app(Settings(archives=[str(bad)], access_log=False))
    r = call(app, "GET", "/readyz")
    assert r.status_code == 503
    body = r.json()
    assert body["status"] == "not_ready" and body["datasets"][0]["n_corrupt"] == 1
    assert "checksum" in body["datasets"][0]["problems"][0]
    assert call(app, "GET", "/healthz").status_code == 200
    lazy = create_app(Settings(archives=[str(archive_path)], verify="lazy", access_log=False))
    st = lazy.state.shadowmatch
    assert not next(iter(st.datasets)).verified
    r = call(lazy, "GET", "/readyz")
    assert r.status_code == 200 and r.json()["datasets"][0]["verified"] is True
    off = create_app(Settings(archives=[str(bad)], verify="off", access_log=False))
    assert call(off, "GET", "/readyz").status_code == 200
    empty = create_app(Settings(archives=[], access_log=False))
    r = call(empty, "GET", "/readyz")
    assert r.status_code == 503 and "no archives" in r.json()["message"]


def test_unknown_archive_path_fails_at_startup(tmp_path: Path) -> None:
    from shadowmatch.core.errors import ArchiveError

    with pytest.raises(ArchiveError, match="cannot open"):
        create_app(Settings(archives=[str(tmp_path / "missing.pmtiles")]))


def test_openapi_documents_every_route(app: Any) -> None:
    spec = call(app, "GET", "/openapi.json").json()
    ops = {op["operationId"]: (path, method) for path, item in spec["paths"].items() for method, op in item.items()}
    assert set(ops) == {"list_datasets", "get_tilejson", "get_tile", "get_tile_manifest", "match_epoch",
                        "match_batch", "list_nav", "get_nav_file", "healthz", "readyz", "metrics"}
    assert ops["get_tile"] == ("/v1/datasets/{dataset}/tiles/{z}/{x}/{y}", "get")
    batch = spec["paths"]["/v1/match/batch"]["post"]
    assert set(batch["requestBody"]["content"]) == {"application/json", "text/plain"}
    assert "BatchRequest" in spec["components"]["schemas"] and "Epoch" in spec["components"]["schemas"]
    tile = spec["paths"]["/v1/datasets/{dataset}/tiles/{z}/{x}/{y}"]["get"]
    assert {"200", "304", "404"} <= set(tile["responses"])
    for path, item in spec["paths"].items():
        for op in item.values():
            if path.startswith("/v1"):  # each route lists the errors it can give (test_conventions checks them)
                assert "429" in op["responses"], path


def _comparable(r: httpx.Response) -> tuple[int, dict[str, str], bytes]:
    h = {k: v for k, v in r.headers.items() if k not in ("x-request-id", "date")}
    body = r.content
    if r.headers.get("content-type") in ("application/json", "application/problem+json"):
        j = r.json()
        j.pop("request_id", None)
        body = json.dumps(j, sort_keys=True).encode()
        h.pop("content-length", None)
    return r.status_code, h, body


def test_tile_fast_path_matches_the_route(make_settings: Any, tiles: list[TileId]) -> None:
    """The fast path answers exactly as the FastAPI route does, for successes and every fallback."""
    t = tiles[0]
    url = f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}"
    apps = {fast: create_app(make_settings(tile_fast_path=fast, api_keys=["k"], cors_origins=["https://a.org"]))
            for fast in (True, False)}
    etags = {call(app, "GET", url, headers={"X-API-Key": "k"}).headers["etag"] for app in apps.values()}
    (etag,) = etags
    cases: list[tuple[str, dict[str, str]]] = [
        (url, {"X-API-Key": "k"}),
        (url + "?v=test-0001", {"X-API-Key": "k", "Accept-Encoding": "gzip"}),
        (url, {"X-API-Key": "k", "If-None-Match": etag}),
        (url, {"X-API-Key": "k", "If-None-Match": '"nope"'}),
        (url, {"X-API-Key": "k", "Origin": "https://a.org"}),
        (url, {}),
        (url, {"X-API-Key": "bad"}),
        (f"/v1/datasets/street/tiles/19/{t.x + 50}/{t.y}", {"X-API-Key": "k"}),
        ("/v1/datasets/street/tiles/3/9/0", {"X-API-Key": "k"}),
        ("/v1/datasets/nope/tiles/19/1/1", {"X-API-Key": "k"}),
        ("/v1/datasets/street/tiles/99/1/1", {"X-API-Key": "k"}),
    ]
    for u, h in cases:
        a = _comparable(call(apps[True], "GET", u, headers=h))
        b = _comparable(call(apps[False], "GET", u, headers=h))
        assert a == b, (u, h, a[:2], b[:2])
    for fast, app in apps.items():
        text = call(app, "GET", "/metrics").text
        assert 'shadowmatch_tiles_served_total{dataset="street",result="200"} 5.0' in text, fast
        assert ('shadowmatch_http_requests_total{method="GET",route="/v1/datasets/{dataset}/tiles/{z}/{x}/{y}",'
                'status="304"} 1.0') in text, fast


def test_fast_path_rate_limit_one_token_per_request(make_settings: Any, tiles: list[TileId]) -> None:
    t = tiles[0]
    app = create_app(make_settings(rate_limit_per_s=0.001, rate_limit_burst=3))
    codes = [call(app, "GET", u).status_code for u in (
        f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}",  # fast path
        "/v1/datasets/street/tiles/19/1/1",  # fast path, then the route's 404: one token, not two
        f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}",
        f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}",
    )]
    assert codes == [200, 404, 200, 429]
    r = call(app, "GET", f"/v1/datasets/street/tiles/{t.z}/{t.x}/{t.y}")
    assert r.status_code == 429 and int(r.headers["retry-after"]) > 1 and r.json()["error"] == "rate_limited"
