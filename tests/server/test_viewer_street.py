"""The viewer shows the street: building outlines from the tiles' edges, a basemap, the matched drive over them.

In headless Chromium against a real ``shadowmatch serve`` of the generated street canyon (two rows of box
buildings whose walls are known exactly, tests/support/canyon.py), with a raster basemap served from
127.0.0.1 (``--basemap``; nothing from a CDN):

* by pixel: building outlines where the model's street-facing walls are, none in the middle of the street
  or on the flat roofs; the basemap's colour where nothing else is drawn;
* a simulated walk along both footpaths matched with /v1/match/batch: the matched track and its 95 %
  ellipses drawn *over* the outlines (where an ellipse crosses a wall, the ellipse's colour shows), the
  ellipses hidden and shown again with their switch;
* the coordinates under the cursor, and the matched track exported as GPX (read back with gpxpy) and GeoJSON
  (validated with the geojson-pydantic models).

Screenshots: ``test-artifacts/viewer/street-landing.png``, ``street-drive.png``, ``street-skyplot.png``.
"""

from __future__ import annotations

import http.server
import io
import itertools
import json
import math
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shadowmatch.cli import main
from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
from shadowmatch.core.match.fix import Fix
from shadowmatch.server.launch import running_server
from tests.server.test_viewer import _count, _png, _rgb, _save, browser, built_static  # noqa: F401
from tests.support.canyon import LAT0, LON0, build_canyon_archive
from tests.support.toyworld import street_canyon

BUILDINGS = "#5b3a29"
ELLIPSE = "#0050ff"
TRACK = "#0a2a80"
BASEMAP_RGB = (200, 228, 205)


@pytest.fixture(scope="module")
def canyon_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_canyon_archive(tmp_path_factory.mktemp("viewer-canyon"))


@pytest.fixture(scope="module")
def walk(canyon_archive: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("viewer-walk")
    a = enu_to_geodetic(0.0, -30.0, 0.0, LAT0, LON0, 0.0)
    b = enu_to_geodetic(0.0, 30.0, 0.0, LAT0, LON0, 0.0)
    out = d / "walk.jsonl"
    assert main(["-q", "simulate", "--archive", str(canyon_archive), "--footpaths",
                 f"{float(a[0]):.9f},{float(a[1]):.9f}", f"{float(b[0]):.9f},{float(b[1]):.9f}",
                 "--street-width-m", "20", "--footpath-offset-m", "1.5", "--interval-s", "2", "--seed", "7",
                 "-o", str(out), "--truth", str(d / "truth.csv")]) == 0
    return out


class _Tiles(http.server.BaseHTTPRequestHandler):
    """A raster basemap: every z/x/y is the same 256 × 256 PNG of one colour."""

    png = b""

    def do_GET(self) -> None:
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Content-Length", str(len(self.png)))
        self.end_headers()
        self.wfile.write(self.png)

    def log_message(self, *args: Any) -> None:
        pass


@pytest.fixture(scope="module")
def basemap_url() -> Iterator[str]:
    from PIL import Image

    buf = io.BytesIO()
    Image.new("RGB", (256, 256), BASEMAP_RGB).save(buf, format="PNG")
    _Tiles.png = buf.getvalue()
    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Tiles)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
    finally:
        srv.shutdown()
        srv.server_close()


def _idle(b: Any) -> None:
    """Wait until the map has drawn everything it is loading (a repaint, then MapLibre's 'idle')."""
    b.wait_for("new Promise(r => { const m = window.shadowmatchViewer.map; m.once('idle', () => r(true)); "
               "m.triggerRepaint(); })", 30)


def _project(b: Any, lonlat: list[tuple[float, float]]) -> np.ndarray:
    """Map-canvas pixels (x, y) of lon/lat points, as the page projects them."""
    pts = json.dumps([list(p) for p in lonlat])
    return np.array(b.evaluate(f"{pts}.map(p => {{ const q = window.shadowmatchViewer.map.project(p); return [q.x, q.y]; }})"))


def _enu_lonlat(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = enu_to_geodetic(e, n, 0.0, LAT0, LON0, 0.0)
    return float(lon), float(lat)


def _hits(img: np.ndarray, px: np.ndarray, color: str, tol: int = 45, r: int = 2) -> np.ndarray:
    """Per pixel position: is ``color`` within ``r`` pixels of it?"""
    want = _rgb(color)
    out = []
    h, w = img.shape[:2]
    for x, y in px:
        xi, yi = round(x), round(y)
        if not (r <= xi < w - r and r <= yi < h - r):
            out.append(False)
            continue
        win = img[yi - r:yi + r + 1, xi - r:xi + r + 1]
        out.append(bool(np.any(np.all(np.abs(win - want) <= tol, axis=-1))))
    return np.array(out)


def _facade_points() -> tuple[list[tuple[float, float]], list[tuple[float, float]], list[tuple[float, float]]]:
    """Points on the street-facing walls, on the street's centre line, and on the roofs' middles (lon, lat)."""
    boxes, street = street_canyon(width_m=20.0, length_m=100.0, depth_m=30.0)
    walls, centre, roofs = [], [], []
    for bx in boxes:
        if abs(bx.north_m) > 38 or bx.length_m < 6:
            continue
        side = -1.0 if bx.east_m < 0 else 1.0
        facade_e = bx.east_m - side * bx.width_m / 2  # the wall that faces the street
        for t in np.linspace(-0.35, 0.35, 7):
            walls.append(_enu_lonlat(facade_e, bx.north_m + t * bx.length_m))
        roofs.append(_enu_lonlat(bx.east_m, bx.north_m))
    for n in np.linspace(-35, 35, 15):
        centre.append(_enu_lonlat(0.0, float(n)))
    return walls, centre, roofs


@pytest.mark.slow
def test_viewer_shows_the_street_and_the_matched_drive(browser: Any, built_static: Path, canyon_archive: Path,  # noqa: F811
                                                       walk: Path, basemap_url: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import gpxpy
    from geojson_pydantic import FeatureCollection

    b = browser
    env = {**os.environ, "SHADOWMATCH_STATIC_DIR": str(built_static)}
    st = "window.shadowmatchViewer.state"
    with running_server({"canyon": canyon_archive}, env=env,
                        serve_args=["--log-format", "text", "--no-access-log", "--basemap", basemap_url]) as srv:
        b.navigate(f"{srv.url}/")
        b.wait_for("document.body.dataset.ready === '1'", 60)
        assert b.evaluate(f"{st}.basemap") == {"url": basemap_url, "kind": "raster"}
        outlines = b.wait_for(f"{st}.outlines.edges > 0 && {st}.outlines", 30)
        assert outlines["tiles"] == len(b.evaluate(f"Array.from({st}.datasets[0].tiles)")), outlines

        # the basemap's colour where nothing is drawn: the margin below the dataset's tiles (fitted with 40 px)
        _idle(b)
        first = _png(b.screenshot(b.rect("#map")))
        west_px = _project(b, [(_coverage_west(canyon_archive), LAT0)])[0][0]
        assert west_px > 12, "the map should show some space west of the tiles"
        h = first.shape[0]
        margin = first[h // 2 - 10:h // 2 + 10, 2:int(west_px) - 4].reshape(-1, 3)
        assert np.mean(np.all(np.abs(margin - np.array(BASEMAP_RGB)) <= 12, axis=-1)) > 0.8, margin[:3].tolist()

        # zoom onto the street, wait for the outlines of the tiles in view and the basemap tiles
        b.evaluate(f"void window.shadowmatchViewer.map.jumpTo({{center: [{LON0}, {LAT0}], zoom: 19.3}})")
        b.evaluate("window.shadowmatchViewer.refreshOutlines().then(() => true)")
        b.wait_for(f"{st}.outlines.edges > 0 && window.shadowmatchViewer.map.loaded()", 30)
        _idle(b)
        map_rect = b.rect("#map")
        landing = b.screenshot(map_rect)
        img = _png(landing)

        walls, centre, roofs = _facade_points()
        on_walls = _hits(img, _project(b, walls), BUILDINGS)
        assert on_walls.mean() >= 0.9, f"outlines on {on_walls.sum()} of {len(walls)} wall points"
        assert _hits(img, _project(b, centre), BUILDINGS).mean() <= 0.05, "outlines in the middle of the street"
        assert _hits(img, _project(b, roofs), BUILDINGS, r=1).mean() <= 0.2, "outlines in the middle of flat roofs"

        # the coordinates under the cursor
        p = _project(b, [(LON0, LAT0)])[0]
        b.call("Input.dispatchMouseEvent", type="mouseMoved", x=float(p[0] + map_rect["x"]), y=float(p[1] + map_rect["y"]))
        cur = b.wait_for(f"{st}.cursor", 10)
        assert math.hypot(*geodetic_to_enu(cur[1], cur[0], 0.0, LAT0, LON0, 0.0)[:2]) < 1.0
        assert f"{LAT0:.4f}" in b.evaluate("document.getElementById('cursor').textContent")
        legend = b.evaluate("document.getElementById('map-legend').textContent")
        for label in ("building outlines", "conventional fix", "shadow-matching fix", "matched track", "95 % ellipse",
                      "grid point, outdoor"):
            assert label in legend, label

        # the walk matched: track, fixes and ellipses drawn over the outlines
        b.paste("#obs-input", walk.read_text())
        n_epochs = len(walk.read_text().splitlines())
        b.wait_for(f"{st}.epochs.length === {n_epochs}", 10)
        b.click_element("#match-btn")
        drawn = b.wait_for(f"{st}.match && {st}.drawnFixes && {st}.drawnFixes", 90)
        res = b.evaluate(f"{st}.match")
        assert res["n_epochs"] == n_epochs and res["n_ok"] >= 0.8 * n_epochs, res["n_ok"]
        assert drawn["track"] == res["n_ok"] and drawn["ellipses"] >= 0.8 * res["n_ok"]
        b.evaluate(f"void window.shadowmatchViewer.map.jumpTo({{center: [{LON0}, {LAT0}], zoom: 19.3}})")
        _idle(b)
        layers = b.evaluate("window.shadowmatchViewer.map.getStyle().layers.map(l => l.id)")
        assert layers.index("basemap") < layers.index("buildings") < layers.index("ellipses-line") \
            < layers.index("track") < layers.index("matched")
        drive = b.screenshot(map_rect)
        img = _png(drive)
        assert _count(img, TRACK, 30) > 100, "the matched track is not drawn"

        # where an ellipse's ring crosses a street-facing wall, the ellipse shows (it is drawn over the outline)
        fixes = [Fix.model_validate(f) for f in res["fixes"]]
        crossings = _ring_wall_crossings(fixes)
        assert len(crossings) >= 3, "no ellipse crosses a wall: the test walk should come close to them"
        px = _project(b, crossings)
        over = _hits(img, px, ELLIPSE, tol=40, r=1)
        assert over.mean() >= 0.8, f"the ellipse is over the outline at {over.sum()} of {len(px)} crossings"

        # the ellipses switched off and on again
        b.click_element("#show-ellipses")
        assert b.evaluate(f"{st}.ellipsesVisible") is False
        assert b.evaluate("window.shadowmatchViewer.map.getLayoutProperty('ellipses-line', 'visibility')") == "none"
        _idle(b)
        hidden = _png(b.screenshot(map_rect))
        assert _hits(hidden, px, ELLIPSE, tol=40, r=1).mean() <= 0.3, "ellipses still drawn when switched off"
        b.click_element("#show-ellipses")
        assert b.evaluate(f"{st}.ellipsesVisible") is True

        # the track exported as GPX and GeoJSON, read back
        gpx = gpxpy.parse(b.evaluate("window.shadowmatchViewer.exportTrack('gpx')"))
        pts = [q for t in gpx.tracks for s in t.segments for q in s.points]
        ok = [f for f in fixes if f.ok]
        assert len(pts) == len(ok)
        for q, f in zip(pts, ok, strict=True):
            assert abs(q.latitude - (f.lat_deg or 0)) < 1e-8 and abs(q.longitude - (f.lon_deg or 0)) < 1e-8
            assert q.time is not None and abs((q.time - f.utc).total_seconds()) < 1e-3
        fc = FeatureCollection.model_validate_json(b.evaluate("window.shadowmatchViewer.exportTrack('geojson')"))
        kinds = [f.properties["kind"] for f in fc.features if f.properties]
        assert kinds.count("fix") == len(fixes) and kinds.count("track") == 1 and kinds.count("ellipse95") == drawn["ellipses"]
        assert b.evaluate("document.getElementById('export-gpx').disabled") is False
        b.click_element("#export-gpx")  # the download itself: no error on the page

        # a row of the table: the sky plot at that fix with the epoch's satellites
        b.evaluate("document.querySelector('#fix-rows tr.ok').click()")
        sky = b.wait_for(f"{st}.selection && {st}.selection.elDeg && {st}.sky.satellites.length > 0 && {st}.sky", 30)
        assert sky["boundary"] and sum(sky["drawn"][k] for k in ("strong", "weak", "not_tracked")) > 5
        canvas = b.evaluate("(() => { const c = document.getElementById('skyplot'); c.scrollIntoView({block: 'center'}); "
                            "const r = c.getBoundingClientRect(); return {x: r.x + c.clientLeft, y: r.y + c.clientTop, "
                            "width: c.width, height: c.height}; })()")
        sky_png = b.screenshot(canvas)
        assert b.page_errors() == [] and b.evaluate(f"{st}.errors") == []
    paths = [_save("street-landing.png", landing), _save("street-drive.png", drive), _save("street-skyplot.png", sky_png)]
    with capsys.disabled():
        print("\nstreet screenshots: " + ", ".join(str(p) for p in paths))


def _coverage_west(archive: Path) -> float:
    """The west edge [deg] of the archive's tiles."""
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.tiling import TileScheme

    with ArchiveReader(archive) as r:
        scheme = TileScheme(int(r.metadata["zoom"]), int(r.metadata["points_per_side"]))
        return min(scheme.tile_bounds(t)[0] for t in r.tile_ids())


def _ring_wall_crossings(fixes: list[Fix]) -> list[tuple[float, float]]:
    """(lon, lat) points where a fix's 95 % ellipse ring crosses a street-facing wall (east = ±10 m) along a
    building (not across a gap between two)."""
    from shadowmatch.core.export import ellipse_ring

    boxes, _ = street_canyon(width_m=20.0, length_m=100.0, depth_m=30.0)
    spans = [(bx.east_m - (1 if bx.east_m > 0 else -1) * bx.width_m / 2, bx.north_m - bx.length_m / 2 + 1.0,
              bx.north_m + bx.length_m / 2 - 1.0) for bx in boxes]
    out: list[tuple[float, float]] = []
    for f in fixes:
        ring = ellipse_ring(f)
        if ring is None:
            continue
        enu = [geodetic_to_enu(la, lo, 0.0, LAT0, LON0, 0.0)[:2] for lo, la in ring]
        for (e1, n1), (e2, n2) in itertools.pairwise(enu):
            for wall_e, n_lo, n_hi in spans:
                if (e1 - wall_e) * (e2 - wall_e) < 0:
                    t = (wall_e - e1) / (e2 - e1)
                    n = n1 + t * (n2 - n1)
                    if n_lo <= n <= n_hi and abs(n) < 38:
                        out.append(_enu_lonlat(wall_e, float(n)))
    return out
