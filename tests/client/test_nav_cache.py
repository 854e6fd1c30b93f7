"""The SDK's navigation cache and raw measurements: the server's navigation files cached with a region,
raw epochs matched on the device offline exactly as the server matches them, and the errors."""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path

import httpx
import pytest

from shadowmatch.client import Client, IntegrityError, MissingNavError
from shadowmatch.core.obs.observations import utc_to_gps_millis
from tests.support.navfile import gps_nav_text, synthetic_table
from tests.support.rawfixture import table_to_raw_epochs

from .conftest import DATASET, ORIGIN_LAT_DEG, ORIGIN_LON_DEG, Toy, start_server

TOE = datetime(2021, 5, 19, 2, 0, tzinfo=UTC)
T_RX = datetime(2021, 5, 19, 2, 20, tzinfo=UTC)


@pytest.fixture(scope="module")
def nav_server(toy: Toy, tmp_path_factory: pytest.TempPathFactory):
    d = tmp_path_factory.mktemp("nav")
    (d / "synth1390.21n").write_text(gps_nav_text(TOE, tuple(range(1, 25))), encoding="ascii")
    with start_server(toy, {"SHADOWMATCH_NAV": json.dumps([str(d)])}) as s:
        yield s


def _raw_epochs(n: int = 3) -> list[dict]:
    """Raw measurements at the toy archive's origin, a second apart."""
    text = gps_nav_text(TOE, tuple(range(1, 25)))
    out = []
    for k in range(n):
        t = utc_to_gps_millis(T_RX) / 1000.0 + k
        (ep,) = table_to_raw_epochs(synthetic_table(text, t, ORIGIN_LAT_DEG, ORIGIN_LON_DEG))
        out.append(json.loads(ep.model_dump_json(exclude_none=True)))
    return out


def _no_network(request: httpx.Request) -> httpx.Response:
    raise AssertionError(f"offline matching made a request: {request.url}")


def test_nav_is_cached_with_the_region_and_revalidated(nav_server, toy: Toy, tmp_path: Path) -> None:
    with Client(nav_server.url, cache_dir=tmp_path) as c:
        d = c.download_region(DATASET, toy.bbox, progress=False, name="street", nav=True)
        assert d.n_tiles > 0
        entries = c.nav_cache.entries()
        assert list(entries) == ["synth1390.21n"] and entries["synth1390.21n"]["regions"] == ["street"]
        assert entries["synth1390.21n"]["systems"] == "G"
        again = c.download_nav("other")
        assert again.n_files == 1 and again.n_fetched == 0 and "GPS ephemerides" in again.coverage
        assert c.nav_cache.entries()["synth1390.21n"]["regions"] == ["other", "street"]
        assert c.nav_cache.evict("street") == 0  # still held for "other"
        assert c.nav_cache.evict("other") > 0 and c.nav_cache.entries() == {}


def test_raw_epochs_match_offline_as_on_the_server(nav_server, toy: Toy, tmp_path: Path) -> None:
    raw = _raw_epochs()
    with Client(nav_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False, nav=True)
        remote = c.match_remote(raw, DATASET, filter="none")
        remote_one = c.match_remote(raw[0], DATASET)
    with Client("http://127.0.0.1:9", cache_dir=tmp_path, transport=httpx.MockTransport(_no_network)) as c:
        local = c.match(raw, DATASET, offline=True, filter="none")
        local_one = c.match(raw[0], DATASET, offline=True)
    assert len(local) == len(remote) == 3 and all(f.ok for f in local)
    for a, b in zip(local, remote, strict=True):
        assert (a.lat_deg, a.lon_deg, a.init_lat_deg, a.init_lon_deg) == pytest.approx(
            (b.lat_deg, b.lon_deg, b.init_lat_deg, b.init_lon_deg), abs=1e-9)
    assert abs(local[0].init_lat_deg - ORIGIN_LAT_DEG) < 1e-6  # our SPP on the synthetic sky
    assert local_one.lat_deg == pytest.approx(remote_one.lat_deg, abs=1e-9)


def test_offline_raw_match_without_cached_nav_says_so(toy: Toy, tmp_path: Path, nav_server) -> None:
    with Client(nav_server.url, cache_dir=tmp_path) as c:
        c.download_region(DATASET, toy.bbox, progress=False)  # tiles, no nav
    with Client("http://127.0.0.1:9", cache_dir=tmp_path, transport=httpx.MockTransport(_no_network)) as c:
        with pytest.raises(MissingNavError, match="download_nav") as exc:
            c.match(_raw_epochs(1)[0], DATASET, offline=True)
        assert len(exc.value.times) == 1
    with Client(nav_server.url, cache_dir=tmp_path) as c:  # online: the files are fetched first
        assert c.match(_raw_epochs(1)[0], DATASET).ok
        assert list(c.nav_cache.entries()) == ["synth1390.21n"]


def test_a_navigation_file_that_does_not_parse_is_not_cached(tmp_path: Path) -> None:
    def handler(request: httpx.Request) -> httpx.Response:
        if request.url.path == "/v1/nav":
            return httpx.Response(200, json={"files": [{"name": "bad.nav", "systems": "G"}], "coverage": "?"})
        return httpx.Response(200, content=b"not a navigation file", headers={"etag": '"x"'})

    with Client("http://nav.test", cache_dir=tmp_path, transport=httpx.MockTransport(handler)) as c:
        with pytest.raises(IntegrityError, match="does not parse"):
            c.download_nav()
        assert c.nav_cache.entries() == {}

    def evil(request: httpx.Request) -> httpx.Response:
        if request.url.path == "/v1/nav":
            return httpx.Response(200, json={"files": [{"name": "..%2Fx"}], "coverage": "?"})
        return httpx.Response(200, content=gps_nav_text(TOE).encode(), headers={"etag": '"y"'})

    with Client("http://nav.test", cache_dir=tmp_path, transport=httpx.MockTransport(evil)) as c:
        with pytest.raises(IntegrityError, match="not a plain file name"):
            c.download_nav()
