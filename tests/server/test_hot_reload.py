"""Archive hot reload: a replaced or added archive is served without a restart (SIGHUP, and the watch of the
archives' files and folders), with its ETags changed; a bad replacement is refused and the old one kept."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from shadowmatch.server.app import create_app
from shadowmatch.server.launch import running_server
from shadowmatch.server.settings import Settings
from tests.server.conftest import make_test_archive


def _replace(path: Path, **kw: object) -> None:
    """Write a new archive beside ``path`` and rename it over (the way archives are to be replaced)."""
    tmp = path.with_name(path.name + ".tmp")
    make_test_archive(tmp, **kw)  # type: ignore[arg-type]
    os.replace(tmp, path)


def _tile_path(c: TestClient | httpx.Client, ds: str) -> tuple[str, str]:
    tj = c.get(f"/v1/datasets/{ds}").json()
    m = c.get(f"/v1/datasets/{ds}/tiles?bbox={','.join(map(str, tj['bounds']))}").json()
    t = m["tiles"][0]
    return tj["build_id"], f"/v1/datasets/{ds}/tiles/{t['z']}/{t['x']}/{t['y']}"


def test_replaced_added_removed_and_refused(tmp_path: Path) -> None:
    folder = tmp_path / "archives"
    folder.mkdir()
    single = make_test_archive(tmp_path / "single.pmtiles", build_id="single-1")
    make_test_archive(folder / "alpha.pmtiles", build_id="alpha-1", seed=1)
    app = create_app(Settings(archives=[str(single), str(folder)], access_log=False, reload_interval_s=0))
    reg = app.state.shadowmatch.datasets
    with TestClient(app) as c:
        assert sorted(d["id"] for d in c.get("/v1/datasets").json()["datasets"]) == ["alpha", "single"]
        build, tile = _tile_path(c, "single")
        assert build == "single-1"
        r1 = c.get(tile)
        tj_etag = c.get("/v1/datasets/single").headers["etag"]
        assert reg.reload() == {"added": [], "replaced": [], "removed": [], "refused": []}

        # replaced: new build id, new tile bytes, new ETags; an If-None-Match with the old ETag is a 200 now
        _replace(single, build_id="single-2", seed=9)
        make_test_archive(folder / "beta.pmtiles", build_id="beta-1", seed=2)  # added to the folder
        (folder / "ignored.pmtiles.tmp").write_bytes(b"half written")  # not *.pmtiles: not looked at
        ch = reg.reload()
        assert ch["replaced"] == ["single"] and ch["added"] == ["beta"] and not ch["refused"], ch
        assert c.get("/v1/datasets/single").json()["build_id"] == "single-2"
        assert c.get("/v1/datasets/single").headers["etag"] != tj_etag
        r2 = c.get(tile, headers={"If-None-Match": r1.headers["etag"]})
        assert r2.status_code == 200 and r2.headers["etag"] != r1.headers["etag"] and r2.content != r1.content
        assert _tile_path(c, "beta")[0] == "beta-1"

        # a replacement that is not an archive: refused, the previous one still served, counted
        bad = single.with_name("bad.tmp")
        bad.write_bytes(b"PMTiles? no" * 100)
        os.replace(bad, single)
        ch = reg.reload()
        assert ch["refused"] == ["single"] and not ch["replaced"], ch
        assert c.get("/v1/datasets/single").json()["build_id"] == "single-2"
        assert c.get(tile).status_code == 200
        assert reg.reload()["refused"] == []  # the same bad file is not tried (and logged) again
        assert 'shadowmatch_archive_reloads_total{change="refused"} 1.0' in c.get("/metrics").text

        # removed from the folder: no longer served
        (folder / "alpha.pmtiles").unlink()
        assert reg.reload()["removed"] == ["alpha"]
        assert c.get("/v1/datasets/alpha").status_code == 404
        assert 'shadowmatch_archive_reloads_total{change="added"} 1.0' in c.get("/metrics").text


@pytest.mark.slow
def test_serve_picks_up_archives_by_watch_and_by_sighup(tmp_path: Path) -> None:
    folder = tmp_path / "served"
    folder.mkdir()
    arch = make_test_archive(folder / "street.pmtiles", build_id="street-1")
    # the watch: every 0.3 s
    with running_server({}, serve_args=[str(folder), "--reload-interval-s", "0.3", "--log-format", "text"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=10) as c:
        build, tile = _tile_path(c, "street")
        etag = c.get(tile).headers["etag"]
        _replace(arch, build_id="street-2", seed=4)
        make_test_archive(folder / "second.pmtiles", build_id="second-1", seed=6)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and c.get("/v1/datasets/street").json()["build_id"] != "street-2":
            time.sleep(0.2)
        assert c.get("/v1/datasets/street").json()["build_id"] == "street-2"
        assert c.get(tile).headers["etag"] != etag  # the tile answers' header memo was dropped too
        while time.monotonic() < deadline and c.get("/v1/datasets/second").status_code != 200:
            time.sleep(0.2)
        assert c.get("/v1/datasets/second").status_code == 200
    # SIGHUP, with the watch off
    with running_server({}, serve_args=[str(folder), "--reload-interval-s", "0", "--log-format", "text"]) as srv, \
            httpx.Client(base_url=srv.url, timeout=10) as c:
        make_test_archive(folder / "third.pmtiles", build_id="third-1", seed=7)
        time.sleep(1.0)
        assert c.get("/v1/datasets/third").status_code == 404  # no watch: not yet
        srv.proc.send_signal(signal.SIGHUP)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and c.get("/v1/datasets/third").status_code != 200:
            time.sleep(0.2)
        assert c.get("/v1/datasets/third").json()["build_id"] == "third-1"
        assert srv.proc.poll() is None  # SIGHUP reloads; it does not stop the server
