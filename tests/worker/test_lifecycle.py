"""Fault drills of ``shadowmatch build`` as a process: two builds on one output (the second says who holds it,
the first finishes; before: both failed, one with an ``OSError`` traceback, and left a staging folder), and a
``kill -9`` of a build with worker processes (they end with it; before: 4 workers of ~100 MB were alive 212 s
later), then a rerun that resumes. Also the inputs that gave tracebacks or lost buildings silently: one line
each, and skipped buildings counted in the summary and the archive's metadata."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from shadowmatch.core.errors import ArchiveError
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.worker.lifecycle import BuildLock

SYNTHETIC = ["--synthetic", "--synthetic-size-m", "400", "--spacing-m", "0.7", "--no-progress"]


def _build_cmd(out: Path, *args: str) -> list[str]:
    return [sys.executable, "-m", "shadowmatch.cli", "build", *args, "-o", str(out)]


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}


def test_a_lock_says_who_holds_it(tmp_path: Path) -> None:
    out = tmp_path / "city.pmtiles"
    with BuildLock(out):
        code = ("import sys; from shadowmatch.worker.lifecycle import BuildLock\n"
                f"try:\n    BuildLock({str(out)!r}).acquire()\nexcept Exception as e:\n    print(e)")
        got = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
        assert f"is being built by another build (pid {os.getpid()} on " in got, got
        with pytest.raises(ArchiveError, match="another build"):  # flock is per open file: also within a process
            BuildLock(out).acquire()
    assert not (tmp_path / "city.pmtiles.lock").exists()
    with BuildLock(out):  # free again
        pass


@pytest.mark.slow
def test_two_builds_on_one_output(tmp_path: Path) -> None:
    out = tmp_path / "city.pmtiles"
    first = subprocess.Popen(_build_cmd(out, *SYNTHETIC, "--workers", "1"), env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "city.pmtiles.lock").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        second = subprocess.run(_build_cmd(out, *SYNTHETIC, "--workers", "1"), env=_env(), capture_output=True,
                                text=True, timeout=120)
        assert first.poll() is None, "the first build ended before the second was tried: make it longer"
        assert second.returncode == 1 and "Traceback" not in second.stderr, second.stderr[-2000:]
        assert f"is being built by another build (pid {first.pid} on " in second.stderr, second.stderr
        _, err = first.communicate(timeout=600)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0, err[-2000:]
    with ArchiveReader(out) as r:
        assert len(r) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["city.pmtiles"]  # no staging folder, no lock left


def _descendants(pid: int) -> list[int]:
    psutil = pytest.importorskip("psutil")
    try:
        return [c.pid for c in psutil.Process(pid).children(recursive=True)]
    except psutil.NoSuchProcess:
        return []


def _alive(pid: int) -> bool:
    psutil = pytest.importorskip("psutil")
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.mark.slow
def test_kill_9_of_a_build_takes_its_workers_with_it_and_a_rerun_resumes(tmp_path: Path) -> None:
    out = tmp_path / "city.pmtiles"
    proc = subprocess.Popen(_build_cmd(out, *SYNTHETIC, "--workers", "2"), env=_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120
        staged = tmp_path / "city.pmtiles.staging"
        while time.monotonic() < deadline:  # the pool is up and has staged a tile
            workers = _descendants(proc.pid)
            if len(workers) >= 2 and staged.is_dir() and any(staged.glob("*.tile")):
                break
            time.sleep(0.1)
        assert len(workers) >= 2 and proc.poll() is None, (workers, proc.poll())
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        t_kill = time.monotonic()
        while any(_alive(w) for w in workers) and time.monotonic() < t_kill + 10:
            time.sleep(0.1)
        left = [w for w in workers if _alive(w)]
        print(f"{len(workers)} workers; alive {time.monotonic() - t_kill:.1f} s after the kill: {left}")
        assert not left, left
    finally:
        if proc.poll() is None:
            proc.kill()
        for w in workers:  # what this test started, should the drill fail
            if _alive(w):
                os.kill(w, signal.SIGKILL)
    rerun = subprocess.run(_build_cmd(out, *SYNTHETIC, "--workers", "2", "--json"), env=_env(), capture_output=True,
                           text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert json.loads(rerun.stdout)["cached_tiles"] > 0  # resumed from what was staged before the kill


# --- one line, not a traceback ---------------------------------------------------------------------------

_KML = """<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
<Placemark><name>inf</name><Polygon><extrude>1</extrude><altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs>
<LinearRing><coordinates>114.17,22.3,inf 114.1702,22.3,inf 114.1702,22.3002,inf 114.17,22.3002,inf 114.17,22.3,inf
</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
<Placemark><name>giant</name><Polygon><extrude>1</extrude><altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs>
<LinearRing><coordinates>114.1705,22.3,1e9 114.1707,22.3,1e9 114.1707,22.3002,1e9 114.1705,22.3002,1e9 114.1705,22.3,1e9
</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
<Placemark><name>ok</name><Polygon><extrude>1</extrude><altitudeMode>relativeToGround</altitudeMode><outerBoundaryIs>
<LinearRing><coordinates>114.171,22.3,20 114.1712,22.3,20 114.1712,22.3002,20 114.171,22.3002,20 114.171,22.3,20
</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>
</Document></kml>
"""


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("models")
    (d / "city.kml").write_text(_KML)
    (d / "deep.city.json").write_text('{"type": "CityJSON", "version": "1.1", "CityObjects": {}, "vertices": '
                                      + "[" * 100_000 + "]" * 100_000 + "}")
    return {"kml": d / "city.kml", "deep": d / "deep.city.json"}


def _one_line(out: subprocess.CompletedProcess[str], needle: str) -> None:
    assert out.returncode == 1, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], out.stderr[-2000:]


@pytest.mark.parametrize("args, needle", [
    (["-o", "/proc/shadowmatch-x.pmtiles"], "cannot build there"),
    (["-o", "{tmp}/city.pmtiles", "--staging", "ftp://127.0.0.1:1/staging"], "cannot make the staging area"),
    (["-o", "{tmp}/city.pmtiles", "--scheduler", "tcp://127.0.0.1:1"], "cannot reach a Dask scheduler there"),
    (["-o", "{tmp}/city.pmtiles", "--workers", "100000"], "--workers must be in [1, "),
], ids=["proc", "ftp-staging", "no-scheduler", "workers"])
def test_bad_build_options_are_one_line(models: dict[str, Path], tmp_path: Path, args: list[str], needle: str) -> None:
    cmd = [sys.executable, "-m", "shadowmatch.cli", "-q", "build", str(models["kml"]),
           *(a.replace("{tmp}", str(tmp_path)) for a in args)]
    _one_line(subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=120), needle)


def test_a_cityjson_nested_100000_deep_is_one_line(models: dict[str, Path], tmp_path: Path) -> None:
    out = subprocess.run(_build_cmd(tmp_path / "x.pmtiles", "-q", str(models["deep"])), env=_env(),
                         capture_output=True, text=True, timeout=120)
    _one_line(out, "nests deeper than it can be read")


def test_skipped_buildings_are_counted_and_inf_warns_nothing(models: dict[str, Path], tmp_path: Path) -> None:
    out_path = tmp_path / "city.pmtiles"
    out = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-m", "shadowmatch.cli", "build",
                          str(models["kml"]), "-o", str(out_path), "--workers", "1", "--no-progress"], env=_env(),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "Warning:" not in out.stderr, out.stderr[-3000:]
    assert "2 model features skipped (" in out.stdout and "1 × NaN or infinite coordinate" in out.stdout, out.stdout
    with ArchiveReader(out_path) as r:
        skipped = r.metadata["skipped_features"]
    assert sum(skipped.values()) == 2 and skipped["NaN or infinite coordinate"] == 1, skipped
    quiet = subprocess.run(_build_cmd(tmp_path / "q.pmtiles", str(models["kml"]), "--workers", "1", "--json", "-q"),
                           env=_env(), capture_output=True, text=True, timeout=300)
    assert json.loads(quiet.stdout)["n_skipped"] == 2  # -q hides the warning, not the count
