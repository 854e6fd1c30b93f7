"""The viewer at ``/`` and the offline ``/docs``.

* without the built assets, ``/`` and ``/docs`` answer 404 with how to build them (HTML or JSON);
* with them, the pages reference only same-origin assets, and the server answers 200 for each;
* the build (``js/viewer/build.mjs``) is reproducible: twice the same bytes;
* in headless Chromium against a real ``shadowmatch serve``: the page draws the datasets' tiles, a click
  decodes the tile in the browser (the same boundary as the Python decoder) and draws its sky plot, a pasted
  JSON epoch's satellites are drawn in their classes, pasted NMEA and JSON epochs are matched with
  /v1/match/batch and the fixes and ellipses drawn, and a local .pmtiles file is read in the browser.
  Screenshots go to ``test-artifacts/viewer/`` (printed).

Needs node + ``npm ci --prefix js`` (the build) and Debian's chromium; skips cleanly without them, fails
instead where ``$SHADOWMATCH_REQUIRE`` names ``viewer`` / ``browser`` (``.ci/run`` sets it).
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.core.tiles.tileformat import decode_tile
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.server.app import create_app
from shadowmatch.server.launch import running_server
from shadowmatch.server.routes_viewer import BUILD_COMMAND, DEFAULT_STATIC_DIR, DOCS_FILES, VIEWER_FILES
from tests.server.conftest import CENTER_LON_DEG, make_test_archive
from tests.support.tooling import JS_DIR, REPO, chromium, js_installed, need, node

BUILD = JS_DIR / "viewer" / "build.mjs"
ARTIFACTS = Path(os.environ.get("SHADOWMATCH_ARTIFACTS", REPO / "test-artifacts")) / "viewer"


def _complete(folder: Path) -> bool:
    return all((folder / f).is_file() for f in (*VIEWER_FILES, *DOCS_FILES))


def _build(out: Path) -> None:
    exe = node()
    assert exe is not None
    r = subprocess.run([exe, str(BUILD), "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.fixture(scope="module")
def built_static(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The built static folder: the package's (``npm run build --prefix js`` wrote it), else a fresh build."""
    if _complete(DEFAULT_STATIC_DIR):
        return DEFAULT_STATIC_DIR
    need("viewer", node() is not None and js_installed(),
         f"the viewer is not built and cannot be built here (needs node and `npm ci --prefix js`): `{BUILD_COMMAND}`")
    out = tmp_path_factory.mktemp("static")
    _build(out)
    return out


def _client(archive_path: Path, static: Path) -> TestClient:
    from shadowmatch.server.settings import Settings

    return TestClient(create_app(Settings(archives=[f"street={archive_path}"], access_log=False, static_dir=static)))


# --- without a build ---------------------------------------------------------------------------------


def test_without_a_build_root_and_docs_say_how_to_build(archive_path: Path, tmp_path: Path) -> None:
    c = _client(archive_path, tmp_path / "not-built")
    for path in ("/", "/docs"):
        r = c.get(path, headers={"Accept": "text/html,application/xhtml+xml"})
        assert r.status_code == 404 and r.headers["content-type"].startswith("text/html")
        assert BUILD_COMMAND.replace("&", "&amp;") in r.text and "not built" in r.text
        r = c.get(path, headers={"Accept": "application/json"})
        assert r.status_code == 404 and r.json()["error"] == "not_found"
        assert BUILD_COMMAND in r.json()["message"] and r.json()["request_id"]
    r = c.get("/static/viewer/viewer.js")
    assert r.status_code == 404 and r.json()["error"] == "not_found"
    assert c.get("/v1/datasets").status_code == 200  # the API does not need the viewer
    assert c.get("/redoc").status_code == 404  # no ReDoc (it would load from a CDN)


def test_a_partial_build_names_what_is_missing(archive_path: Path, tmp_path: Path) -> None:
    (tmp_path / "viewer").mkdir()
    (tmp_path / "viewer" / "index.html").write_text("<!doctype html>")
    c = _client(archive_path, tmp_path)
    r = c.get("/", headers={"Accept": "application/json"})
    assert r.status_code == 404 and "viewer/viewer.js" in r.json()["message"]


# --- with a build ------------------------------------------------------------------------------------

_REF = re.compile(r"""(?:src|href)\s*=\s*["']([^"']+)["']""", re.I)


def _same_origin_refs(c: TestClient, path: str) -> list[str]:
    """The asset references of the page at ``path``: each must be same-origin and answer 200."""
    r = c.get(path, headers={"Accept": "text/html"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    refs = _REF.findall(r.text)
    # Swagger UI's inline script loads the schema from a relative URL too
    refs += re.findall(r"""url:\s*['"]([^'"]+)['"]""", r.text)
    assert not re.search(r"https?://", r.text), f"{path} names an absolute URL"
    base = httpx.URL("http://testserver").join(path)
    out = []
    for ref in refs:
        if ref.startswith("data:"):
            continue
        u = base.join(ref)
        assert u.host == "testserver" and u.scheme == "http", f"{path} references {ref}: not same-origin"
        a = c.get(u.raw_path.decode())
        assert a.status_code == 200, f"{path} references {ref}: {a.status_code}"
        assert a.content, ref
        out.append(u.path)
    return out


def test_docs_and_viewer_reference_only_same_origin_assets(archive_path: Path, built_static: Path) -> None:
    c = _client(archive_path, built_static)
    docs = _same_origin_refs(c, "/docs")
    assert {"/static/docs/swagger-ui-bundle.js", "/static/docs/swagger-ui.css", "/openapi.json"} <= set(docs)
    page = c.get("/docs").text
    assert '"validatorUrl": null' in page  # no calls to the public validator either
    viewer = _same_origin_refs(c, "/")
    assert {"/static/viewer/viewer.js", "/static/viewer/viewer.css"} <= set(viewer)
    js = c.get("/static/viewer/viewer.js")
    assert js.headers["content-type"].split(";")[0] in ("text/javascript", "application/javascript")
    # the MapLibre worker the bundle loads from beside itself
    assert c.get("/static/viewer/maplibre-gl-worker.mjs").status_code == 200
    assert c.get("/static/../settings.py").status_code == 404
    assert "/" not in c.get("/openapi.json").json()["paths"]  # the pages are not API operations


def test_build_is_reproducible(tmp_path: Path) -> None:
    """Two builds of the same sources and lock file are byte-identical (and build.json lists their hashes)."""
    need("viewer", node() is not None and js_installed(), f"needs node and `npm ci --prefix {JS_DIR}`")
    a, b = tmp_path / "a", tmp_path / "b"
    _build(a)
    _build(b)
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files_a == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files_a:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), f"{rel} differs between two builds"
    import hashlib

    manifest = json.loads((a / "build.json").read_text())
    for rel, meta in manifest["files"].items():
        assert hashlib.sha256((a / rel).read_bytes()).hexdigest() == meta["sha256"], rel
    assert set(manifest["packages"]) >= {"maplibre-gl", "pmtiles", "swagger-ui-dist", "fzstd", "esbuild"}


def test_committed_bundle_is_a_fresh_build(tmp_path: Path) -> None:
    """The package's static folder is committed (so a checkout and the wheel serve / and /docs without Node):
    a fresh build of the sources and lock file gives exactly its bytes."""
    need("viewer", node() is not None and js_installed(), f"needs node and `npm ci --prefix {JS_DIR}`")
    out = tmp_path / "fresh"
    _build(out)
    fresh = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    committed = sorted(p.relative_to(DEFAULT_STATIC_DIR).as_posix() for p in DEFAULT_STATIC_DIR.rglob("*") if p.is_file())
    assert committed == fresh, "the committed static folder has other files than a fresh build"
    for rel in fresh:
        assert (out / rel).read_bytes() == (DEFAULT_STATIC_DIR / rel).read_bytes(), (
            f"{rel} differs from a fresh build: run `{BUILD_COMMAND}` and commit server/shadowmatch/server/static")


def test_git_tracks_the_bundle() -> None:
    """What the README's two commands rely on: the built files are in git, not ignored."""
    git = shutil.which("git")
    if git is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run([git, "ls-files", "server/shadowmatch/server/static"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout.split()
    assert {f"server/shadowmatch/server/static/{f}" for f in (*VIEWER_FILES, *DOCS_FILES, "build.json")} <= set(tracked)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_server_wheel_serves_the_viewer_and_docs(archive_path: Path, tmp_path: Path) -> None:
    """``pip wheel server/``: the wheel carries the static folder, and an app serving from it answers / and /docs."""
    import sys
    import zipfile

    src = tmp_path / "src"
    shutil.copytree(REPO / "server", src / "server", ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--disable-pip-version-check",
                        "-w", str(tmp_path / "dist"), str(src / "server")], capture_output=True, text=True, timeout=540)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("shadowmatch_server-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        for f in (*VIEWER_FILES, *DOCS_FILES, "build.json"):
            assert f"shadowmatch/server/static/{f}" in names, f
            assert z.read(f"shadowmatch/server/static/{f}") == (DEFAULT_STATIC_DIR / f).read_bytes(), f
        z.extractall(tmp_path / "site")
    c = _client(archive_path, tmp_path / "site" / "shadowmatch" / "server" / "static")
    assert {"/static/viewer/viewer.js", "/static/viewer/viewer.css"} <= set(_same_origin_refs(c, "/"))
    assert "/static/docs/swagger-ui-bundle.js" in _same_origin_refs(c, "/docs")


# --- in a browser ------------------------------------------------------------------------------------

FINE_LON = CENTER_LON_DEG + 0.0015  # east of the 'street' dataset: the two do not overlap
LOCAL_LON = CENTER_LON_DEG + 0.0032


@pytest.fixture(scope="module")
def viewer_archives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("viewer-archives")
    return {
        "street": make_test_archive(d / "street.pmtiles"),
        "fine": make_test_archive(d / "fine.pmtiles", points_per_side=32, n_az=72, seed=3, build_id="fine-0001",
                                  center_lon_deg=FINE_LON, name="fine street"),
        "local": make_test_archive(d / "local.pmtiles", points_per_side=16, n_az=36, seed=5,
                                   build_id="local-0001", center_lon_deg=LOCAL_LON, name="local file"),
    }


@pytest.fixture
def browser(tmp_path: Path) -> Iterator[Any]:
    exe = chromium()
    need("browser", exe is not None, "Chromium is not installed (apt-get install -y chromium chromium-driver)")
    try:
        import websockets.sync.client  # noqa: F401
    except ImportError:
        need("browser", False, "the websockets package is not installed (it comes with uvicorn[standard])")
    from tests.support.cdp import Chromium

    assert exe is not None
    with Chromium(exe, tmp_path / "chromium-profile", width=1280, height=900, timeout_s=60) as b:
        yield b


def _python_boundary(archive: Path, tile: dict[str, int], grid_index: int) -> np.ndarray:
    with ArchiveReader(archive) as r:
        payload = r.get_payload(TileId(tile["z"], tile["x"], tile["y"]))
        assert payload is not None
        d = decode_tile(payload)
    k = int(np.searchsorted(d.point_index, grid_index))
    assert d.point_index[k] == grid_index
    return np.asarray(d.el_deg[k], dtype=np.float64)


def _region_center(archive: Path) -> tuple[float, float]:
    with ArchiveReader(archive) as r:
        b = r.metadata["bounds"]
    return (b[0] + b[2]) / 2, (b[1] + b[3]) / 2


def _epoch(lon: float, lat: float, boundary: np.ndarray, utc: str, fix_offset_m: float) -> dict[str, Any]:
    """Satellites all round the sky, tracked when above the boundary (strong, or weak when low), not tracked
    when behind a building; the initial fix ``fix_offset_m`` east of the truth."""
    n = len(boundary)
    sats = []
    for i, (az, el) in enumerate([(5, 70), (40, 25), (85, 15), (100, 55), (140, 35), (178, 40), (200, 20),
                                  (235, 60), (265, 12), (290, 30), (320, 45), (355, 20), (60, 80), (250, 75)]):
        blocked = el <= boundary[int(az / 360 * n) % n]
        cn0 = None if blocked else (32.0 if el < 30 else 46.0)
        sats.append({"constellation": "G" if i < 8 else "E", "prn": i + 1, "az_deg": float(az), "el_deg": float(el),
                     "cn0_dbhz": cn0, "tracked": not blocked})
    dlon = fix_offset_m / (111_320.0 * math.cos(math.radians(lat)))
    return {"utc": utc, "fix": {"lat_deg": lat, "lon_deg": lon + dlon, "accuracy_m": 8.0, "source": "user"},
            "satellites": sats}


def _nmea(sentence: str) -> str:
    c = 0
    for ch in sentence:
        c ^= ord(ch)
    return f"${sentence}*{c:02X}"


def _nmea_log(lon: float, lat: float, epoch: dict[str, Any], n: int) -> str:
    """``n`` seconds of GGA + RMC + GSV at (lon, lat) with the epoch's satellites (GPS ones only: GPGSV)."""
    la = f"{int(lat):02d}{(lat - int(lat)) * 60:08.5f},N"
    lo = f"{int(lon):03d}{(lon - int(lon)) * 60:08.5f},E"
    gps = [s for s in epoch["satellites"] if s["constellation"] == "G"]
    lines = []
    for i in range(n):
        t = f"0231{i:02d}.00"
        lines.append(_nmea(f"GPGGA,{t},{la},{lo},1,08,1.0,5.0,M,2.0,M,,"))
        lines.append(_nmea(f"GPRMC,{t},A,{la},{lo},0.0,0.0,190521,,,A"))
        groups = [gps[k:k + 4] for k in range(0, len(gps), 4)]
        for g, chunk in enumerate(groups):
            body = ",".join(f"{s['prn']:02d},{int(s['el_deg']):02d},{int(s['az_deg']):03d},"
                            f"{'' if s['cn0_dbhz'] is None else int(s['cn0_dbhz'])}" for s in chunk)
            lines.append(_nmea(f"GPGSV,{len(groups)},{g + 1},{len(gps):02d},{body}"))
    return "\r\n".join(lines) + "\r\n"


def _png(data: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"), dtype=np.int32)


def _rgb(hex_color: str) -> np.ndarray:
    return np.array([int(hex_color[i:i + 2], 16) for i in (1, 3, 5)])


def _near(px: np.ndarray, color: str, tol: int = 40) -> bool:
    return bool(np.all(np.abs(px - _rgb(color)) <= tol))


def _count(img: np.ndarray, color: str, tol: int = 30) -> int:
    return int(np.sum(np.all(np.abs(img - _rgb(color)) <= tol, axis=-1)))


def _sky_xy(az: float, el: float, size: int = 340) -> tuple[int, int]:
    radius = size / 2 - 22
    r = radius * (90 - el) / 90
    return round(size / 2 + r * math.sin(math.radians(az))), round(size / 2 - r * math.cos(math.radians(az)))


def _click_lonlat(b: Any, lon: float, lat: float) -> None:
    xy = b.evaluate(f"(() => {{ const m = window.shadowmatchViewer.map; const p = m.project([{lon}, {lat}]); "
                    "const r = m.getContainer().getBoundingClientRect(); return [p.x + r.x, p.y + r.y]; })()")
    b.click(xy[0], xy[1])


def _save(name: str, data: bytes) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    p = ARTIFACTS / name
    p.write_bytes(data)
    return p


@pytest.mark.slow
def test_viewer_in_headless_chromium(browser: Any, built_static: Path, viewer_archives: dict[str, Path],
                                     capsys: pytest.CaptureFixture[str]) -> None:
    b = browser
    env = {**os.environ, "SHADOWMATCH_STATIC_DIR": str(built_static)}
    served = {k: v for k, v in viewer_archives.items() if k != "local"}
    with running_server(served, env=env, serve_args=["--log-format", "text", "--no-access-log"]) as srv:
        b.navigate(f"{srv.url}/")
        b.wait_for("document.body.dataset.ready === '1'", 60)
        st = "window.shadowmatchViewer.state"

        # 1. coverage: both datasets listed with their 4 tiles, drawn on the map
        items = b.evaluate("Array.from(document.querySelectorAll('#datasets li'), li => li.textContent)")
        assert len(items) == 2 and all("4 tiles" in t for t in items), items
        assert b.evaluate(f"{st}.errors") == []
        map_rect = b.rect("#map")
        img = _png(b.screenshot(map_rect))
        tiles_drawn = _count(img, "#1f77b4", 25) + _count(img, "#9467bd", 25)
        assert tiles_drawn > 200, "the tile outlines are not drawn"

        # 2. a click in the fine dataset's street: the tile decoded in the browser, its sky plot drawn
        lon, lat = _region_center(viewer_archives["fine"])
        lat += 0.00008
        _click_lonlat(b, lon, lat)
        sel = b.wait_for(f"{st}.selection && {st}.selection.elDeg && {st}.selection", 30)
        assert sel["dataset"] == "fine" and sel["source"] == "server" and sel["nAz"] == 72
        assert sel["outdoorIndex"] >= 0 and sel["distanceM"] < 3.0, sel
        assert any(f"/v1/datasets/fine/tiles/{sel['z']}/{sel['x']}/{sel['y']}" in u for u in b.evaluate(f"{st}.requests"))
        boundary = _python_boundary(viewer_archives["fine"], sel, sel["gridIndex"])
        np.testing.assert_allclose(sel["elDeg"], boundary, atol=1e-4)  # browser decoder = Python decoder
        assert boundary.max() > 20 and boundary.min() < 5, "the test point should see buildings and open sky"
        assert "tile 19/" in b.evaluate("document.getElementById('sky-info').textContent")

        # 3. a pasted JSON epoch: satellites drawn in their classes over the boundary
        truth = sel["pointLonLat"]
        epochs = [_epoch(truth[0], truth[1], boundary, f"2021-05-19T02:30:0{i}Z", 6.0 + i) for i in range(3)]
        b.paste("#obs-input", json.dumps(epochs))
        sky = b.wait_for(f"{st}.sky && {st}.sky.satellites.length === 14 && {st}.sky", 10)
        want = {"strong": 0, "weak": 0, "not_tracked": 0}
        for s in epochs[0]["satellites"]:
            want["not_tracked" if not s["tracked"] else ("weak" if s["cn0_dbhz"] < 40 else "strong")] += 1
        assert {k: sky["drawn"][k] for k in want} == want and min(want.values()) >= 1, sky["drawn"]
        assert b.evaluate("document.getElementById('match-dataset').value") == "fine"

        canvas = b.evaluate("(() => { const c = document.getElementById('skyplot'); c.scrollIntoView({block: 'center'}); "
                            "const r = c.getBoundingClientRect(); return {x: r.x + c.clientLeft, y: r.y + c.clientTop, "
                            "width: c.width, height: c.height}; })()")
        sky_png = b.screenshot(canvas)
        img = _png(sky_png)
        assert img.shape[:2] == (340, 340)
        colors = {"strong": "#2ca02c", "weak": "#ff7f0e", "not_tracked": "#d62728"}
        for s in sky["satellites"]:
            x, y = _sky_xy(s["az_deg"], s["el_deg"])
            assert _near(img[y, x], colors[s["class"]]), (s, img[y, x].tolist())
        # buildings where the decoded boundary is high, sky where it is low (bin centres avoid the 30° spokes)
        n = len(boundary)
        sat_xy = [_sky_xy(s["az_deg"], s["el_deg"]) for s in sky["satellites"]]
        checks = {"grey": [0, 0], "sky": [0, 0]}
        for k in range(n):
            az = (k + 0.5) * 360 / n
            if boundary[k] > 20:
                x, y, kind, color = *_sky_xy(az, boundary[k] / 2), "grey", "#8c8c8c"
            elif boundary[k] < 3:
                x, y, kind, color = *_sky_xy(az, 45.0), "sky", "#eef5fb"
            else:
                continue
            if min(math.hypot(x - sx, y - sy) for sx, sy in sat_xy) < 12:
                continue
            checks[kind][0] += 1
            checks[kind][1] += _near(img[y, x], color, 25)
        for kind, (total, hits) in checks.items():
            assert total >= 3 and hits >= 0.9 * total, (kind, hits, total)

        # 4. NMEA pasted and matched: conventional fixes drawn, the NMEA statistics shown
        b.paste("#obs-input", _nmea_log(truth[0] + 6.0 / 103_000, truth[1], epochs[0], 2))
        b.wait_for("document.getElementById('obs-kind').textContent.startsWith('NMEA')", 10)
        # its GSV satellites are drawn on the sky plot, in their classes (GPS only: the log has GPGSV only)
        sky = b.wait_for(f"{st}.epochs.length === 2 && {st}.sky.satellites.length === 8 && {st}.sky", 10)
        gps = [s for s in epochs[0]["satellites"] if s["constellation"] == "G"]
        assert sorted(s["id"] for s in sky["satellites"]) == sorted(f"G{s['prn']:02d}" for s in gps)
        assert sum(sky["drawn"][k] for k in ("strong", "weak", "not_tracked")) == 8
        assert sky["drawn"]["not_tracked"] == sum(not s["tracked"] for s in gps)
        b.click_element("#match-btn")
        b.wait_for(f"{st}.match && {st}.match.nmea_stats", 60)
        assert b.evaluate(f"{st}.match.n_epochs") == 2
        assert "NMEA" in b.evaluate("document.getElementById('match-status').textContent")

        # 5. the JSON epochs matched: conventional fixes, matched fixes and their 95 % ellipses drawn
        b.paste("#obs-input", json.dumps(epochs))
        b.wait_for(f"{st}.epochs.length === 3", 10)
        b.click_element("#match-btn")
        b.wait_for(f"{st}.match && {st}.match.nmea_stats === null && {st}.drawnFixes", 60)
        res = b.evaluate(f"{st}.match")
        drawn = b.evaluate(f"{st}.drawnFixes")
        assert res["dataset"] == "fine" and res["n_epochs"] == 3 and res["n_ok"] >= 1, res
        assert drawn == {"conventional": 3, "matched": res["n_ok"], "ellipses": res["n_ok"], "track": res["n_ok"]}, drawn
        rows = b.evaluate("document.querySelectorAll('#fix-rows tr').length")
        assert rows == 3
        b.wait_for("window.shadowmatchViewer.map.loaded()", 20)
        img = _png(b.screenshot(map_rect))
        assert _count(img, "#e4002b") >= 20, "conventional fixes not drawn"
        assert _count(img, "#0050ff") >= 20, "matched fixes / ellipses not drawn"
        full = b.screenshot()

        # 6. a local archive, read in the browser with the pmtiles library, and a click in it
        b.set_files("#pmtiles-file", [viewer_archives["local"]])
        b.wait_for(f"{st}.datasets.some(d => d.source === 'file' && d.tiles.size === 4)", 30)
        llon, llat = _region_center(viewer_archives["local"])
        b.wait_for("window.shadowmatchViewer.map.loaded()", 20)
        _click_lonlat(b, llon, llat + 0.00005)
        sel = b.wait_for(f"{st}.selection && {st}.selection.source === 'file' && {st}.selection", 30)
        np.testing.assert_allclose(sel["elDeg"], _python_boundary(viewer_archives["local"], sel, sel["gridIndex"]),
                                   atol=1e-4)
        assert not any("/tiles/" in u and "local" in u for u in b.evaluate(f"{st}.requests"))

        assert b.page_errors() == [] and b.evaluate(f"{st}.errors") == []
    paths = [_save("viewer.png", full), _save("skyplot.png", sky_png), _save("local-archive.png", b.screenshot())]
    with capsys.disabled():
        print("\nviewer screenshots: " + ", ".join(str(p) for p in paths))


def test_tooling_is_there_in_ci() -> None:
    """Where .ci/run asked for them, node and Chromium are installed (the other tests would fail, not skip)."""
    need("browser", chromium() is not None, "Chromium is not installed")
    need("node", shutil.which("node") is not None, "node is not installed")
