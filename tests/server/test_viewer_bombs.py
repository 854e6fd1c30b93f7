"""Fault drill: the viewer in headless Chromium clicks a tile that is a decompression bomb (a 2 GiB zstd frame
behind a valid header and CRC, served as stored: ``SHADOWMATCH_VERIFY=off``). It shows the decoder's error and
the renderer's peak memory does not grow by the bomb (before: the viewer reached 2 GB). The viewer bundles
``@shadowmatch/tileformat``, so this checks the decoder as built into the page."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter
from shadowmatch.server.launch import running_server
from tests.server.conftest import make_test_archive
from tests.server.test_viewer import _click_lonlat, _region_center, browser, built_static  # noqa: F401 (fixtures)
from tests.support.bombs import make_bomb

GROWTH_MB = 300


@pytest.fixture(scope="module")
def bomb_archive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("viewer-bombs")
    good = make_test_archive(d / "good.pmtiles", points_per_side=16, n_az=36, seed=7, build_id="bomb-0001")
    out = d / "bombs.pmtiles"
    with ArchiveReader(good) as r:
        tiles = {t: make_bomb(r.get_payload(t) or b"", 2 << 30, "declared") for t in r.tile_ids()}
        meta = dict(r.metadata)
    mp = pytest.MonkeyPatch()
    mp.setattr("shadowmatch.core.tiles.archive.verify_tile", lambda payload, expect=None: None)  # the writer refuses bombs
    try:
        with ArchiveWriter(out, meta) as w:
            for t, payload in tiles.items():
                w.add_tile(t, payload)
    finally:
        mp.undo()
    return out


def _renderer_hwm_mb(b: Any) -> float:
    """The peak RSS [MB] of the Chromium renderer process(es) of ``b``: the largest."""
    psutil = pytest.importorskip("psutil")
    best = 0.0
    for p in psutil.Process(b.proc.pid).children(recursive=True):
        try:
            if "--type=renderer" not in " ".join(p.cmdline()):
                continue
            for line in Path(f"/proc/{p.pid}/status").read_text().splitlines():
                if line.startswith("VmHWM:"):
                    best = max(best, int(line.split()[1]) / 1024)
        except (psutil.NoSuchProcess, FileNotFoundError):
            continue
    return best


@pytest.mark.slow
def test_the_viewer_refuses_a_bomb(browser: Any, built_static: Path, bomb_archive: Path) -> None:  # noqa: F811
    b = browser
    env = {**os.environ, "SHADOWMATCH_STATIC_DIR": str(built_static), "SHADOWMATCH_VERIFY": "off"}
    with running_server({"bombs": bomb_archive}, env=env, serve_args=["--log-format", "text", "--no-access-log"]) as srv:
        b.navigate(f"{srv.url}/")
        b.wait_for("document.body.dataset.ready === '1'", 60)
        b.wait_for("window.shadowmatchViewer.map.loaded()", 30)
        before = _renderer_hwm_mb(b)
        lon, lat = _region_center(bomb_archive)
        _click_lonlat(b, lon, lat + 0.00005)
        errors = b.wait_for("window.shadowmatchViewer.state.errors.length > 0 && window.shadowmatchViewer.state.errors",
                            60)
        after = _renderer_hwm_mb(b)
    print(f"viewer: renderer peak {before:.0f} MB before the click, {after:.0f} MB after; {errors}")
    assert any("refused before inflating" in e for e in errors), errors
    assert after - before <= GROWTH_MB, (before, after)
