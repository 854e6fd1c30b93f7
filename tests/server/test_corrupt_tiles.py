"""A real ``shadowmatch serve`` over an archive holding a decompression bomb (a 2 GiB zstd frame behind a valid
header and CRC) and a tile with a flipped byte: the start-up check finds both, ``/v1/match`` near them answers
503 (was: 500, and 5.6 GB peak over three requests near the bomb, inflated again on each), and the server stays
small."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import httpx
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.server.launch import running_server
from tests.support.bombs import make_bomb

from .conftest import make_test_archive

PEAK_RSS_MB = 300


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, TileId, TileId]:
    d = tmp_path_factory.mktemp("corrupt")
    good = make_test_archive(d / "good.pmtiles", points_per_side=16, n_az=72, n_tiles_x=2, n_tiles_y=2, seed=3)
    out = d / "bad.pmtiles"
    with ArchiveReader(good) as r:
        ids = r.tile_ids()
        payloads = {t: r.get_payload(t) for t in ids}
        meta = dict(r.metadata)
    bomb_tile, flipped_tile = ids[0], ids[1]
    payloads[bomb_tile] = make_bomb(payloads[bomb_tile] or b"", 2 << 30, "declared")
    flipped = bytearray(payloads[flipped_tile] or b"")
    flipped[len(flipped) // 2] ^= 0xFF
    payloads[flipped_tile] = bytes(flipped)
    mp = pytest.MonkeyPatch()
    mp.setattr("shadowmatch.core.tiles.archive.verify_tile", lambda payload, expect=None: None)  # the writer refuses them
    try:
        with ArchiveWriter(out, meta) as w:
            for t in ids:
                w.add_tile(t, payloads[t] or b"")
    finally:
        mp.undo()
    return out, bomb_tile, flipped_tile


def _peak_rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmHWM")


def _env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update(SHADOWMATCH_LOG_FORMAT="text", **extra)
    return env


def _epoch_near(reader_path: Path, tile: TileId) -> dict[str, Any]:
    with ArchiveReader(reader_path) as r:
        b = r.scheme.tile_bounds(tile)
    lat, lon = (b[1] + b[3]) / 2, (b[0] + b[2]) / 2
    return {"utc": "2021-05-19T02:30:00Z", "fix": {"lat_deg": lat, "lon_deg": lon, "accuracy_m": 5},
            "satellites": [{"constellation": "G", "prn": i + 1, "az_deg": i * 40.0, "el_deg": 20.0 + i * 5,
                            "cn0_dbhz": 40.0, "tracked": i % 2 == 0} for i in range(9)]}


def test_the_start_up_check_finds_the_bomb_and_the_flip(archive: tuple[Path, TileId, TileId]) -> None:
    path, bomb_tile, flipped_tile = archive
    with running_server({"city": path}, env=_env(), ready_path="/healthz") as sp:
        r = httpx.get(f"{sp.url}/readyz", timeout=30)
        assert r.status_code == 503 and r.json()["datasets"][0]["n_corrupt"] == 2, r.text
        problems = " ".join(r.json()["datasets"][0]["problems"])
        assert "refused before inflating" in problems and "checksum" in problems, problems
        assert _peak_rss_mb(sp.proc.pid) <= PEAK_RSS_MB


@pytest.mark.parametrize("which", ["bomb", "flipped"])
def test_matching_near_a_corrupt_tile_is_a_503(archive: tuple[Path, TileId, TileId], which: str) -> None:
    path, bomb_tile, flipped_tile = archive
    tile = bomb_tile if which == "bomb" else flipped_tile
    with running_server({"city": path}, env=_env(SHADOWMATCH_VERIFY="off")) as sp, \
            httpx.Client(base_url=sp.url, timeout=60) as c:
        for _ in range(3):
            r = c.post("/v1/match", json={"dataset": "city", "epoch": _epoch_near(path, tile),
                                          "config": {"radius_m": 5}})
            assert r.status_code == 503 and r.json()["error"] == "archive_corrupt", r.text
            assert str(tile) in r.json()["message"]
        peak = _peak_rss_mb(sp.proc.pid)
        log = sp.log_tail(10**6)
    print(f"{which}: peak RSS {peak:.0f} MB")
    assert peak <= PEAK_RSS_MB
    assert log.count(f"tile {tile} of") == 1 and "Traceback" not in log, log[-3000:]  # logged once
