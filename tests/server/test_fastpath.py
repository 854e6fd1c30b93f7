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
