"""The archive build: contents, determinism, resume after SIGKILL, the CLI."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.core.tiles.edges import brute_force_bin_edges
from shadowmatch.worker.build import build_archive
from shadowmatch.worker.edgesets import model_edges
from shadowmatch.worker.grid import edges_to_ecef, edges_to_tile
from tests.conftest import REPO
from tests.worker.skymask_models import prism_model


@pytest.fixture(scope="module")
def small_model():
    return prism_model(seed=0, n=12, extent_m=60.0, ground_h_m=2.0)


@pytest.mark.parametrize("run_tolerance_deg", [0.0, 0.2])
def test_build_contents_match_the_reference(tmp_path: Path, small_model, run_tolerance_deg: float) -> None:
    """The exact runs (tolerance 0) within the quantisation's few thousandths of a degree; the default merged runs
    (worker/runmerge.py) within 0.2° and 2 % of the distance (plus the same quantisation)."""
    out = tmp_path / "small.pmtiles"
    rep = build_archive(small_model, out, workers=1, progress=False, attribution="test",
                        run_tolerance_deg=run_tolerance_deg)
    assert out.exists() and not (tmp_path / "small.pmtiles.staging").exists()
    assert rep.n_tiles >= 4 and rep.n_outdoor > 10_000 and rep.bytes_per_boundary < 60
    es = edges_to_ecef(model_edges(small_model), small_model.origin_lat_deg, small_model.origin_lon_deg)
    with ArchiveReader(out) as ar:
        md = ar.metadata
        assert md["n_az"] == 360 and md["height_above_ground_m"] == 1.5 and md["attribution"] == "test"
        assert md["build_time"] == "1970-01-01T00:00:00Z"  # in-memory model, no SOURCE_DATE_EPOCH
        assert md["build_params"]["run_tolerance_deg"] == run_tolerance_deg  # the option is recorded
        assert len(ar) == rep.n_tiles
        total = 0
        for t in ar.tile_ids()[:3]:
            dec = ar.get_decoded(t)
            total += len(dec.point_index)
            assert np.allclose(dec.ground_h_m, 2.0)
            sel = np.linspace(0, len(dec.point_index) - 1, 40).astype(int)
            et = edges_to_tile(es, ar.scheme, t)
            _, el, dist = brute_force_bin_edges(
                dec.east_m[sel], dec.north_m[sel], dec.ground_h_m[sel] + 1.5, et.edges_m, 360
            )
            # Decoded from 1 mm quantised edges: within a few thousandths of a degree (and the merging's tolerance).
            assert np.max(np.abs(dec.el_deg[sel] - el)) < 0.02 + run_tolerance_deg
            fin = np.isfinite(dist)
            assert np.array_equal(fin, np.isfinite(dec.dist_m[sel]))
            rtol = 1e-3 if run_tolerance_deg == 0 else 0.02 + 1e-3
            assert np.allclose(dec.dist_m[sel][fin], dist[fin], rtol=rtol, atol=0.01)
        assert total > 0


def test_deterministic_across_workers_and_time(tmp_path: Path, small_model, monkeypatch) -> None:
    a = tmp_path / "a" / "city.pmtiles"
    b = tmp_path / "b" / "city.pmtiles"
    a.parent.mkdir()
    b.parent.mkdir()
    build_archive(small_model, a, workers=1, progress=False)
    build_archive(small_model, b, workers=2, progress=False)
    assert a.read_bytes() == b.read_bytes()
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    c = tmp_path / "c" / "city.pmtiles"
    c.parent.mkdir()
    build_archive(small_model, c, workers=2, progress=False)
    with ArchiveReader(c) as ar:
        assert ar.metadata["build_time"] == "2023-11-14T22:13:20Z"
    assert c.read_bytes() != a.read_bytes()


def test_corrupt_staged_tile_is_recomputed(tmp_path: Path, small_model) -> None:
    out = tmp_path / "x.pmtiles"
    build_archive(small_model, out, workers=1, progress=False, keep_staging=True)
    first = out.read_bytes()
    staged = sorted((tmp_path / "x.pmtiles.staging").glob("*.tile"))
    victim = next(p for p in staged if p.stat().st_size > 100)
    data = bytearray(victim.read_bytes())
    data[60] ^= 0xFF
    victim.write_bytes(bytes(data))
    out.unlink()
    seen = []
    rep = build_archive(small_model, out, workers=1, progress=False, on_result=seen.append)
    assert out.read_bytes() == first
    assert rep.cached_tiles == len(staged) - 1
    assert [r.tile for r in seen if not r.cached] == [r.tile for r in seen if victim.name.startswith(f"{r.tile.z}-{r.tile.x}-{r.tile.y}.")]


_KILL_SCRIPT = """
import sys
sys.path[:0] = {paths!r}
from tests.worker.skymask_models import prism_model
from shadowmatch.worker.build import build_archive
model = prism_model(seed=1, n=60, extent_m=170.0, ground_h_m=0.0)
build_archive(model, sys.argv[1], workers=2, progress=False)
"""


@pytest.mark.slow
def test_resume_after_sigkill_is_byte_identical(tmp_path: Path) -> None:
    paths = [str(REPO), str(REPO / "client"), str(REPO / "worker"), str(REPO / "server")]
    script = tmp_path / "run_build.py"
    script.write_text(_KILL_SCRIPT.format(paths=paths))
    killed = tmp_path / "killed" / "city.pmtiles"
    killed.parent.mkdir()
    staging = Path(f"{killed}.staging")
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    proc = subprocess.Popen([sys.executable, str(script), str(killed)], start_new_session=True, env=env)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if staging.is_dir() and len(list(staging.glob("*.tile"))) >= 4:
                break
            if proc.poll() is not None:
                pytest.fail("the build finished before it could be killed: make the test model bigger")
            time.sleep(0.02)
        else:
            pytest.fail("no tiles staged within 120 s")
        os.killpg(proc.pid, signal.SIGKILL)  # the build and its worker processes, mid-way
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    n_staged = len(list(staging.glob("*.tile")))
    assert not killed.exists() and n_staged >= 4

    from tests.worker.skymask_models import prism_model

    model = prism_model(seed=1, n=60, extent_m=170.0, ground_h_m=0.0)
    rep = build_archive(model, killed, workers=2, progress=False)  # the rerun continues
    assert rep.cached_tiles >= 4 and rep.cached_tiles < rep.n_tiles
    fresh = tmp_path / "fresh" / "city.pmtiles"
    fresh.parent.mkdir()
    build_archive(model, fresh, workers=1, progress=False)
    assert killed.read_bytes() == fresh.read_bytes()
    assert not staging.exists()


def test_cli_build_and_skymask(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from shadowmatch.cli import main

    out = tmp_path / "syn.pmtiles"
    # A few tiles at the synthetic city's centre; --json: the report; progress asked for but stderr is no terminal
    assert main(["-v", "build", "--synthetic", "--bbox", "114.1695,22.2995,114.1705,22.3005", "-o", str(out),
                 "--workers", "1", "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["out_path"] == str(out) and rep["n_tiles"] >= 1 and rep["metadata"]["quantisation"] == {
        "coordinate_quantum_m": 0.001, "elevation_error_max_deg": 0.25, "elevation_error_min_distance_m": 0.3}
    assert "\r" not in cap.err and "skymask:" not in cap.err  # no tqdm frames off a terminal
    assert "build: 1/1 tiles" in cap.err or "tiles, " in cap.err  # progress as INFO log lines instead
    assert out.exists()
    from shadowmatch.worker.boundary import nearest_boundary

    res = nearest_boundary(str(out), 22.3, 114.17)
    assert res["n_az"] == 360 and len(res["el_deg"]) == 360 and res["query_dist_m"] < 50
    assert max(res["el_deg"]) > 10  # inside the city: buildings all around
    png = tmp_path / "sky.png"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["skymask", str(out), "--lat", "22.3", "--lon", "114.17", "--json", "--plot", str(png)]) == 0
    js = json.loads(buf.getvalue())
    assert js["el_deg"] == res["el_deg"]
    assert png.stat().st_size > 5000 and png.read_bytes()[:4] == b"\x89PNG"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["skymask", str(out), "--lat", "22.3", "--lon", "114.17"]) == 0
    assert "az_deg" in buf.getvalue() and len(buf.getvalue().splitlines()) == 362
    # '-': the archive from standard input, the PNG to standard output
    png_out = io.BytesIO()
    saved = sys.stdin, sys.stdout
    fake_in, fake_out = io.TextIOWrapper(io.BytesIO(out.read_bytes())), io.TextIOWrapper(png_out, write_through=True)
    sys.stdin, sys.stdout = fake_in, fake_out
    try:
        assert main(["skymask", "-", "--lat", "22.3", "--lon", "114.17", "--plot", "-"]) == 0
        png = png_out.getvalue()
    finally:
        sys.stdin, sys.stdout = saved
    assert png[:4] == b"\x89PNG" and len(png) > 5000
    # Far away from the archive: a clear error, exit status 1.
    assert main(["skymask", str(out), "--lat", "22.5", "--lon", "114.5"]) == 1


def test_cli_register_is_light() -> None:
    code = (
        "import sys, argparse; import shadowmatch.worker.cli_build as c; "
        "p = argparse.ArgumentParser(); c.register(p.add_subparsers()); "
        "bad = [m for m in ('numba', 'trimesh', 'shapely', 'matplotlib', 'distributed') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_build_is_byte_identical_with_culling_on_and_off(tmp_path: Path, monkeypatch) -> None:
    """The kernel's culls are exact: forcing them on (with a fine grid, so they do skip work) or off
    gives the same archive bytes."""
    import shadowmatch.worker.skymask as driver

    model = prism_model(seed=3, n=40, extent_m=150.0, ground_h_m=0.0)
    real = driver.skymask
    stats: dict[bool, list[dict[str, int]]] = {True: [], False: []}
    out = {}
    for cull in (True, False):
        def forced(*args, cull=cull, **kwargs):  # type: ignore[no-untyped-def]
            kwargs.update(cull=cull, cell_m=16.0, block_cells=2)
            res = real(*args, **kwargs)
            stats[cull].append(res.stats)
            return res

        monkeypatch.setattr(driver, "skymask", forced)
        path = tmp_path / f"cull-{cull}" / "city.pmtiles"
        path.parent.mkdir()
        build_archive(model, path, workers=1, progress=False, run_tolerance_deg=0.0)  # in-process: the patch applies
        out[cull] = path.read_bytes()
    assert stats[True] and stats[False]
    tested = {c: sum(s["edges_tested"] for s in stats[c]) for c in (True, False)}
    assert tested[True] < tested[False]  # the culls did skip work
    assert out[True] == out[False]


@pytest.mark.parametrize("run_tolerance_deg", [0.0, 0.2])
def test_a_format_2_build_holds_the_same_boundaries_in_fewer_bytes(tmp_path: Path, small_model,
                                                                   run_tolerance_deg: float) -> None:
    """``tile_format=2`` stores run ends as residuals of predicted ends: with exact runs every tile decodes to the
    same arrays as format 1's; merged, format 2 breaks the merging's ties and moves run ends toward its predictions
    within the tolerance, so the runs per point are the same and the boundaries within twice the tolerance of
    format 1's (each is within it of the exact one). The metadata says version 2, and the archive is smaller."""
    out1, out2 = tmp_path / "v1.pmtiles", tmp_path / "v2.pmtiles"
    r1 = build_archive(small_model, out1, workers=1, progress=False, run_tolerance_deg=run_tolerance_deg,
                       tile_format=1)
    r2 = build_archive(small_model, out2, workers=1, progress=False, run_tolerance_deg=run_tolerance_deg,
                       tile_format=2)
    assert r2.n_outdoor == r1.n_outdoor and r2.archive_bytes < 0.8 * r1.archive_bytes
    with ArchiveReader(out1) as a1, ArchiveReader(out2) as a2:
        assert a1.metadata["format_version"] == 1 and a2.metadata["format_version"] == 2
        assert a2.metadata["build_params"]["tile_format"] == 2
        assert a1.tile_ids() == a2.tile_ids()
        for t in a1.tile_ids():
            d1, d2 = a1.get_decoded(t), a2.get_decoded(t)
            same = ("run_counts", "ground_h_m") + (("run_lengths", "run_edges", "edges_m") if run_tolerance_deg == 0 else ())
            for k in same:
                np.testing.assert_array_equal(getattr(d2.boundaries, k), getattr(d1.boundaries, k), err_msg=k)
            if run_tolerance_deg == 0:
                np.testing.assert_array_equal(d2.el_deg, d1.el_deg)
            else:
                assert np.abs(d2.el_deg - d1.el_deg).max() <= 2 * run_tolerance_deg + 1e-4


def test_a_format_3_build_holds_the_same_boundaries_in_fewer_bytes(tmp_path: Path, small_model) -> None:
    """``tile_format=3`` stores each boundary as its difference from the envelope of the winners north of it: every
    tile decodes to the same runs, elevations and distances as the default build's (format 2), in fewer bytes."""
    out2, out3 = tmp_path / "v2.pmtiles", tmp_path / "v3.pmtiles"
    r2 = build_archive(small_model, out2, workers=1, progress=False)
    r3 = build_archive(small_model, out3, workers=1, progress=False, tile_format=3)
    assert r3.n_outdoor == r2.n_outdoor and r3.archive_bytes < r2.archive_bytes
    with ArchiveReader(out2) as a2, ArchiveReader(out3) as a3:
        assert a3.metadata["format_version"] == 3 and a3.metadata["build_params"]["tile_format"] == 3
        assert a2.tile_ids() == a3.tile_ids()
        for t in a2.tile_ids():
            d2, d3 = a2.get_decoded(t), a3.get_decoded(t)
            for k in ("run_counts", "run_lengths", "run_edges", "edges_m", "ground_h_m"):
                np.testing.assert_array_equal(getattr(d3.boundaries, k), getattr(d2.boundaries, k), err_msg=k)
            np.testing.assert_array_equal(d3.el_deg, d2.el_deg)
            np.testing.assert_array_equal(d3.dist_m, d2.dist_m)


@pytest.mark.parametrize("tile_format", [2, 3])
def test_cli_build_writes_format_2_and_3(tmp_path: Path, capsys: pytest.CaptureFixture[str], tile_format: int) -> None:
    from shadowmatch.cli import main

    out = tmp_path / "c.pmtiles"
    assert main(["build", "--synthetic", "--bbox", "114.1695,22.2995,114.1705,22.3005", "-o", str(out),
                 "--workers", "1", "--tile-format", str(tile_format), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["metadata"]["format_version"] == tile_format
    with ArchiveReader(out) as ar:
        assert ar.metadata["format_version"] == tile_format
        assert ar.get_decoded(ar.tile_ids()[0]).el_deg.shape[1] == 360
    with pytest.raises(SystemExit) as info:
        main(["build", "--synthetic", "-o", str(tmp_path / "x.pmtiles"), "--tile-format", "4"])
    assert info.value.code == 2 and "--tile-format" in capsys.readouterr().err
