"""The tile fast path answers exactly as the route does, for any z/x/y text and any repetition of the
headers it reads (reliability issue, item 2: Arabic digits, a 3,000-character If-None-Match and two
X-API-Key headers got a tile from the fast path and 422/403 from the route)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.server.app import create_app

from .test_app import _comparable, call


@pytest.fixture(scope="module")
def apps(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, Any]:
    from shadowmatch.server.settings import Settings

    from .conftest import make_test_archive

    path = make_test_archive(tmp_path_factory.mktemp("fast") / "street.pmtiles")
    return {fast: create_app(Settings(archives=[f"street={path}"], access_log=False, api_keys=["good"],
                                      tile_fast_path=fast)) for fast in (True, False)}


@pytest.fixture(scope="module")
def tile(apps: dict[bool, Any]) -> tuple[int, int, int, str]:
    ds = next(iter(apps[True].state.shadowmatch.datasets))
    with ArchiveReader(ds.path) as r:
        t = r.tile_ids()[0]
        return t.z, t.x, t.y, etag_of(bytes(r.get_payload(t) or b""))


def same(apps: dict[bool, Any], url: str, headers: list[tuple[str, str]]) -> tuple[int, str]:
    a = _comparable(call(apps[True], "GET", url, headers=headers))
    b = _comparable(call(apps[False], "GET", url, headers=headers))
    assert a == b, (url, headers, a[:2], b[:2])
    return a[0], a[2][:120].decode(errors="replace")


_DIGITS = {"arabic-indic": 0x660, "devanagari": 0x966, "fullwidth": 0xFF10, "bengali": 0x9E6}


def _spell(n: int, script: str) -> str:
    return "".join(chr(_DIGITS[script] + int(c)) for c in str(n))


@pytest.mark.parametrize("script", sorted(_DIGITS))
def test_non_ascii_digits_are_the_routes_422(apps: dict[bool, Any], tile: Any, script: str) -> None:
    z, x, y, _ = tile
    for part in ("z", "x", "y"):
        zxy = {"z": str(z), "x": str(x), "y": str(y)}
        zxy[part] = _spell(int(zxy[part]), script)
        status, _ = same(apps, f"/v1/datasets/street/tiles/{zxy['z']}/{zxy['x']}/{zxy['y']}", [("X-API-Key", "good")])
        assert status == 422, (script, part)


def test_long_if_none_match_is_the_routes_422(apps: dict[bool, Any], tile: Any) -> None:
    z, x, y, etag = tile
    url = f"/v1/datasets/street/tiles/{z}/{x}/{y}"
    key = ("X-API-Key", "good")
    assert same(apps, url, [key, ("If-None-Match", "x" * 3000)])[0] == 422
    assert same(apps, url, [key, ("If-None-Match", '"a"' + " " * 2045)])[0] == 200  # 2,048: still answered
    # two field lines are one list (RFC 9110 §5.3): together over the limit, or matching in the second
    assert same(apps, url, [key, ("If-None-Match", "x" * 1500), ("If-None-Match", "y" * 1500)])[0] == 422
    assert same(apps, url, [key, ("If-None-Match", '"nope"'), ("If-None-Match", etag)])[0] == 304


@pytest.mark.parametrize("keys, status", [
    (["bad", "good"], 403), (["good", "bad"], 403), (["good", "good"], 403), (["good"], 200), ([], 401), (["bad"], 403),
])
def test_api_key_header_lines_count_alike_everywhere(apps: dict[bool, Any], tile: Any, keys: list[str],
                                                     status: int) -> None:
    z, x, y, _ = tile
    headers = [("X-API-Key", k) for k in keys]
    assert same(apps, f"/v1/datasets/street/tiles/{z}/{x}/{y}", headers)[0] == status
    r = call(apps[True], "GET", "/v1/datasets", headers=headers)
    assert r.status_code == status, r.text


def _coordinate(n: int) -> st.SearchStrategy[str]:
    """Mostly the valid spelling (so that the other parts of a request decide), else an odd one."""
    odd = st.one_of(
        st.just("0" + str(n)), st.just(f"+{n}"), st.just(f" {n}"), st.just(f"{n}.0"),
        st.sampled_from(sorted(_DIGITS)).map(lambda s: _spell(n, s)),
        st.integers(-5, 2**31).map(str), st.text(alphabet="0123456789_-+٠١२３", min_size=0, max_size=12),
    )
    return st.one_of(st.just(str(n)), st.just(str(n)), odd)


_KEYS = [["good"]] * 4 + [[], ["bad"], [""], ["good", "bad"], ["bad", "good"], ["good", "good"]]
_INMS = ["*", '"x"', "x" * 2100, "a" * 1100]


@given(data=st.data())
@settings(max_examples=100, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_fast_path_and_route_agree_on_any_request(apps: dict[bool, Any], tile: Any, data: st.DataObject) -> None:
    z, x, y, etag = tile
    zs, xs, ys = (data.draw(_coordinate(v)) for v in (z, x, y))
    keys = data.draw(st.sampled_from(_KEYS))
    inms = data.draw(st.lists(st.sampled_from([etag, f"W/{etag}", *_INMS]), max_size=3))
    headers = [("X-API-Key", k) for k in keys] + [("If-None-Match", v) for v in inms]
    same(apps, f"/v1/datasets/street/tiles/{zs}/{xs}/{ys}", headers)


# --- the quick answer: a plain tile GET (no keys, no rate limit, no Origin) answered before any middleware ---


@pytest.fixture(scope="module")
def open_apps(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, Any]:
    """Apps without keys or rate limit (where the quick answer applies), with the fast path on and off."""
    from shadowmatch.server.settings import Settings

    from .conftest import make_test_archive

    path = make_test_archive(tmp_path_factory.mktemp("quick") / "street.pmtiles")
    return {fast: create_app(Settings(archives=[f"street={path}"], access_log=True, tile_fast_path=fast))
            for fast in (True, False)}


def _scope(path: str, method: str = "GET", headers: list[tuple[bytes, bytes]] | None = None) -> dict[str, Any]:
    return {"type": "http", "method": method, "path": path, "raw_path": path.encode(), "query_string": b"",
            "headers": headers or [(b"host", b"test")]}


def test_the_quick_answer_takes_only_plain_tile_gets(open_apps: dict[bool, Any], tile: Any) -> None:
    z, x, y, etag = tile
    quick = open_apps[True].front.quick
    url = f"/v1/datasets/street/tiles/{z}/{x}/{y}"
    got = quick(_scope(url))
    assert got is not None and got[0].status == 200 and len(got[0].body) > 0 and got[1] is None
    inm = quick(_scope(url, headers=[(b"if-none-match", etag.encode()), (b"x-request-id", b"r-1")]))
    assert inm is not None and inm[0].status == 304 and inm[0].body == b"" and inm[1] == b"r-1"
    # everything a middleware adds to, or the route answers, takes the whole stack
    assert quick(_scope(url, "HEAD")) is None
    assert quick(_scope(url, headers=[(b"origin", b"https://a.example")])) is None  # CORS headers
    long = _scope(url)
    long["query_string"] = b"q" * 9000
    assert quick(long) is None  # 414 from HttpConventions
    assert quick(_scope(f"/v1/datasets/street/tiles/{z}/{x + 5000}/{y}")) is None  # 404 from the route
    assert quick(_scope("/v1/datasets/nope/tiles/1/0/0")) is None
    assert quick(_scope(url, headers=[(b"if-none-match", b"x" * 3000)])) is None  # the route's 422
    assert open_apps[False].front.quick is None


@given(data=st.data())
@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
def test_the_quick_answer_is_the_whole_stacks(open_apps: dict[bool, Any], tile: Any, data: st.DataObject) -> None:
    """Byte for byte (but the request id), with and without the quick answer, for any request it may see."""
    z, x, y, etag = tile
    zs, xs, ys = (data.draw(_coordinate(v)) for v in (z, x, y))
    inms = data.draw(st.lists(st.sampled_from([etag, f"W/{etag}", *_INMS]), max_size=3))
    extra = data.draw(st.lists(st.sampled_from([("Origin", "https://a.example"), ("X-API-Key", "k"),
                                                ("X-Request-ID", "abc-123")]), max_size=2))
    same(open_apps, f"/v1/datasets/street/tiles/{zs}/{xs}/{ys}", [("If-None-Match", v) for v in inms] + extra)


def test_a_quick_answer_is_counted_logged_and_carries_the_request_id(open_apps: dict[bool, Any], tile: Any,
                                                                     caplog: pytest.LogCaptureFixture) -> None:
    z, x, y, _ = tile
    app = open_apps[True]
    url = f"/v1/datasets/street/tiles/{z}/{x}/{y}"
    with caplog.at_level("INFO", logger="shadowmatch.server.access"):
        r = call(app, "GET", url, headers=[("X-Request-ID", "quick-1")])
    assert r.status_code == 200 and r.headers["x-request-id"] == "quick-1"
    lines = [rec for rec in caplog.records if rec.name == "shadowmatch.server.access"]
    assert len(lines) == 1 and lines[0].request_id == "quick-1"
    assert lines[0].route == "/v1/datasets/{dataset}/tiles/{z}/{x}/{y}"
    assert lines[0].status == 200 and url in lines[0].getMessage()
    text = call(app, "GET", "/metrics").text
    assert 'shadowmatch_http_requests_total{method="GET",route="/v1/datasets/{dataset}/tiles/{z}/{x}/{y}",status="200"}' in text
    assert 'shadowmatch_tiles_served_total{dataset="street",result="200"}' in text
