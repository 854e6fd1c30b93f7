"""Footprint and speed of the thin client.

Prints:

1. **Install size** of the client alone: a fresh venv with ``pip install core/ client/`` (the thin
   distributions); the size of its site-packages [MB], and what the install added to a bare venv.
2. **Import time** of ``shadowmatch.client`` in that venv (median of 7 fresh interpreters; budget
   ≤ 300 ms), the first ``Client(...)`` after it (httpx is imported then, not with the package), and the
   time until an ``Epoch`` can be built and matched (pydantic models and the core's matching imported),
   with ``import numpy, httpx, pydantic, zstandard`` measured in the same run as the baseline.
3. **Cached region size for 1 km²**: the TST model (``$SHADOWMATCH_DATA/hk_tst``, built with the
   worker) or, without the data, the synthetic city: a server serves the archive, the client caches
   the whole model area, and the bytes on disk (tiles and index) are scaled to 1 km² of tile area.
4. **One on-device epoch**: 30 m search radius, 30 satellites, warm cache: ``Client.match(epoch,
   offline=True)`` [ms] (budget ≤ 5 ms), against the core's ``match_epoch`` on the archive itself
   (the baseline: what the SDK adds is the ratio).

Usage: ``python benchmarks/client.py [--skip-venv] [--venv DIR] [--out DIR] [--synthetic]``.
Needs the ``[all]`` install (worker, server) for parts 3 and 4; part 1 needs pip and a package index.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    from shadowmatch.tools.datapaths import shared_data_dir

    return shared_data_dir(Path(__file__).resolve().parents[1])


def dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def site_packages(venv: Path) -> Path:
    out = subprocess.run([str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, check=True)
    return Path(out.stdout.strip())


# --- 1 and 2: install size and import time ----------------------------------------------------------

IMPORT_SNIPPET = """
import time
t = time.perf_counter()
{stmt}
print((time.perf_counter() - t) * 1000)
"""


def time_import(py: Path, stmt: str, runs: int = 7) -> tuple[float, float]:
    """(median, min) wall time [ms] of ``stmt`` in fresh interpreters (after one warm-up run for the
    page cache)."""
    vals = []
    for i in range(runs + 1):
        out = subprocess.run([str(py), "-c", IMPORT_SNIPPET.format(stmt=stmt)], capture_output=True, text=True,
                             cwd=tempfile.gettempdir(), check=True)
        if i:
            vals.append(float(out.stdout.strip()))
    return statistics.median(vals), min(vals)


def bench_install(venv: Path | None) -> dict[str, Any]:
    tmp = None
    if venv is None:
        tmp = tempfile.TemporaryDirectory(prefix="sm-thin-")
        venv = Path(tmp.name) / "venv"
    res: dict[str, Any] = {}
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        bare = dir_bytes(site_packages(venv))
        t0 = time.perf_counter()
        src = venv.parent / "src"
        for part in ("core", "client"):  # clean copies: an in-tree build would leave build/ in the checkout
            if not (src / part).exists():
                shutil.copytree(REPO / part, src / part, ignore=shutil.ignore_patterns(
                    "build", "dist", "*.egg-info", "__pycache__", ".*_cache"))
        subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
                        str(src / "core"), str(src / "client")], check=True)
        res["install_s"] = time.perf_counter() - t0
        res["bare_venv_mb"] = bare / 1e6
    sp = site_packages(venv)
    res["site_packages_mb"] = dir_bytes(sp) / 1e6
    if "bare_venv_mb" in res:
        res["added_mb"] = res["site_packages_mb"] - res["bare_venv_mb"]
    heavy = subprocess.run(
        [str(py), "-c", "import importlib.util as u; print([m for m in ('fastapi','uvicorn','trimesh','numba',"
         "'matplotlib','pandas','dask') if u.find_spec(m)])"], capture_output=True, text=True, check=True)
    res["heavy_present"] = heavy.stdout.strip()
    res["import_deps_ms"] = time_import(py, "import numpy, httpx, pydantic, zstandard")
    res["import_client_ms"] = time_import(py, "import shadowmatch.client")
    res["import_own_ms"] = time_import(
        py, "import numpy, zstandard, pmtiles\nt = time.perf_counter()\nimport shadowmatch.client")
    res["first_client_ms"] = time_import(
        py, "import shadowmatch.client\nt = time.perf_counter()\nshadowmatch.client.Client('http://127.0.0.1:9')")
    res["import_ready_ms"] = time_import(
        py, "import shadowmatch.client, shadowmatch.core.match.matching, shadowmatch.core.obs.observations\n"
            "from shadowmatch.client import Client")
    if tmp is not None:
        tmp.cleanup()
    return res


# --- 3 and 4: cached region and on-device epoch ------------------------------------------------------

def build_archive(out: Path, synthetic: bool) -> tuple[Path, str]:
    from shadowmatch.worker.build import build_archive as build

    tst = data_dir() / "hk_tst" / "model" / "demo_HK_TST_fix.kml"
    if tst.exists() and not synthetic:
        path, what = out / "hk-tst.pmtiles", "TST model (hk_tst/model/demo_HK_TST_fix.kml)"
        if not path.exists():
            from shadowmatch.worker.loaders import load_model

            build(load_model([tst]), path, workers=os.cpu_count() or 1, progress=False, name="hk-tst")
        return path, what
    path, what = out / "synthetic.pmtiles", "synthetic city (400 m × 400 m)"
    if not path.exists():
        from shadowmatch.worker.synthetic import synthetic_city

        build(synthetic_city().model, path, workers=os.cpu_count() or 1, progress=False, name="synthetic")
    return path, what


def thirty_satellite_epoch(reader: Any, lat: float, lon: float) -> Any:
    """An epoch at (lat, lon) with 30 satellites, tracked where the archive's boundary says LOS,
    initial fix 6 m away."""
    import numpy as np

    from shadowmatch.core.geodesy import enu_to_geodetic
    from shadowmatch.core.obs.observations import Constellation, Epoch, InitialFix, SatelliteObs
    from shadowmatch.evaluation.simulation import boundary_at

    b = boundary_at(reader, lat, lon)
    assert b is not None, "the benchmark point is indoors or outside the archive"
    el_b = b[0]
    rng = np.random.default_rng(7)
    sats = []
    for i in range(30):
        az = (i * 137.50776) % 360.0
        el = 8.0 + 77.0 * math.sqrt(rng.uniform())
        los = el > el_b[int(az / 360.0 * len(el_b)) % len(el_b)]
        tracked = bool(los or rng.uniform() < 0.4)
        sats.append(SatelliteObs(constellation=list(Constellation)[i % 4], prn=1 + i // 4 + 8 * (i % 4),
                                 az_deg=az, el_deg=el, cn0_dbhz=(45.0 if los else 27.0) if tracked else None,
                                 tracked=tracked))
    flat, flon, _ = enu_to_geodetic(6.0, 2.0, 0.0, lat, lon, 0.0)
    from datetime import UTC, datetime

    return Epoch(utc=datetime(2024, 5, 1, 3, tzinfo=UTC), satellites=sats,
                 fix=InitialFix(lat_deg=float(flat), lon_deg=float(flon), accuracy_m=10.0))


def outdoor_point(reader: Any) -> tuple[float, float]:
    """A typical outdoor grid point of the archive's middle tile: the one whose mean boundary
    elevation is the median of that tile's outdoor points (a street, neither open nor a corner)."""
    import numpy as np

    tiles = reader.tile_ids()
    d = reader.get_decoded(tiles[len(tiles) // 2])
    m = d.el_deg.mean(axis=1)
    k = int(np.argsort(m)[len(m) // 2])
    return float(d.lat_deg[k]), float(d.lon_deg[k])


def bench_region_and_epoch(out: Path, synthetic: bool) -> dict[str, object]:
    import httpx

    from shadowmatch.client import Client
    from shadowmatch.core.match.matching import MatchConfig, match_epoch
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.server.app import create_app
    from shadowmatch.server.settings import Settings

    res: dict[str, object] = {}
    t0 = time.perf_counter()
    path, what = build_archive(out, synthetic)
    res["model"] = what
    res["archive_build_s"] = time.perf_counter() - t0
    res["archive_mb"] = path.stat().st_size / 1e6
    ds = path.stem
    with ArchiveReader(path) as reader:
        bounds = reader.metadata["bounds"]
        scheme = reader.scheme
        tiles = reader.tile_ids()
        area_m2 = 0.0
        for t in tiles:
            ew, ns = scheme.spacing_m(t)
            area_m2 += ew * ns * scheme.points_per_side**2
        lat, lon = outdoor_point(reader)
        epoch = thirty_satellite_epoch(reader, lat, lon)
        cfg = MatchConfig(radius_m=30.0)
        # baseline: the core on the archive (warm decoded-tile LRU)
        match_epoch(epoch, reader, cfg)
        base = []
        for _ in range(30):
            t = time.perf_counter()
            f0 = match_epoch(epoch, reader, cfg)
            base.append((time.perf_counter() - t) * 1000)

    app = create_app(Settings(archives=[f"{ds}={path}"], access_log=False))

    import asyncio

    from shadowmatch.client import AsyncClient

    cache_dir = out / "cache"
    if cache_dir.exists():
        import shutil

        shutil.rmtree(cache_dir)

    async def download() -> object:
        async with AsyncClient("http://bench", transport=httpx.ASGITransport(app), cache_dir=cache_dir) as c:
            return await c.download_region(ds, bounds, progress=False)

    r = asyncio.run(download())
    disk = dir_bytes(cache_dir)
    res["region_tiles"] = r.n_tiles  # type: ignore[attr-defined]
    res["tile_area_km2"] = area_m2 / 1e6
    res["cached_mb"] = disk / 1e6
    res["cached_mb_per_km2"] = disk / 1e6 / (area_m2 / 1e6)
    with Client("http://127.0.0.1:9", cache_dir=cache_dir) as c:
        f1 = c.match(epoch, ds, offline=True, config={"radius_m": 30.0})
        times = []
        for _ in range(30):
            t = time.perf_counter()
            f1 = c.match(epoch, ds, offline=True, config={"radius_m": 30.0})
            times.append((time.perf_counter() - t) * 1000)
    assert f1.ok and f0.ok and abs(f1.lat_deg - f0.lat_deg) < 1e-12, "SDK and core disagree"
    res["epoch_satellites"] = len(epoch.satellites)
    res["epoch_candidates"] = f1.n_candidates
    res["epoch_sdk_ms"] = statistics.median(times)
    res["epoch_core_ms"] = statistics.median(base)
    res["sdk_over_core"] = res["epoch_sdk_ms"] / res["epoch_core_ms"]  # type: ignore[operator]
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-venv", action="store_true", help="skip the install-size and import-time part")
    ap.add_argument("--venv", type=Path, help="reuse (or create) the thin venv here")
    ap.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "shadowmatch-bench-client")
    ap.add_argument("--synthetic", action="store_true", help="use the synthetic city even if the TST data exists")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results: dict[str, object] = {}
    if not args.skip_venv:
        inst = bench_install(args.venv)
        results.update(inst)
        print("thin client install (pip install core/ client/)")
        if "install_s" in inst:
            print(f"  install time            {inst['install_s']:8.1f} s")
            print(f"  site-packages           {inst['site_packages_mb']:8.1f} MB   "
                  f"(bare venv {inst['bare_venv_mb']:.1f} MB, added {inst['added_mb']:.1f} MB)")
        else:
            print(f"  site-packages           {inst['site_packages_mb']:8.1f} MB")
        print(f"  heavy packages present  {inst['heavy_present']}")
        print("  import time, median (min) of 7 fresh interpreters:")
        d, c, r = inst["import_deps_ms"], inst["import_client_ms"], inst["import_ready_ms"]
        ok = "ok" if c[0] <= 300 else "OVER BUDGET"
        print(f"  import numpy+httpx+pydantic+zstandard {d[0]:6.0f} ms ({d[1]:.0f})   (baseline)")
        print(f"  import shadowmatch.client             {c[0]:6.0f} ms ({c[1]:.0f})   (budget 300 ms: {ok}; "
              f"{c[0] / d[0]:.2f}× the baseline)")
        o = inst["import_own_ms"]
        print(f"  shadowmatch.client on top of its deps {o[0]:6.0f} ms ({o[1]:.0f})   (the SDK's own share; "
              "deps: numpy, zstandard, pmtiles)")
        k = inst["first_client_ms"]
        print(f"  ... then the first Client(...)        {k[0]:6.0f} ms ({k[1]:.0f})   (imports httpx, deferred)")
        print(f"  ... + matching + Epoch models (ready) {r[0]:6.0f} ms ({r[1]:.0f})")
    try:
        rr = bench_region_and_epoch(args.out, args.synthetic)
    except ImportError as exc:
        print(f"region/epoch part skipped: {exc} (install '.[all]')")
    else:
        results.update(rr)
        print(f"cached region: {rr['model']}")
        print(f"  archive                 {rr['archive_mb']:8.2f} MB  (built in {rr['archive_build_s']:.0f} s)")
        print(f"  region                  {rr['region_tiles']:8d} tiles covering {rr['tile_area_km2']:.3f} km²")
        print(f"  on disk (tiles+index)   {rr['cached_mb']:8.2f} MB  → {rr['cached_mb_per_km2']:.1f} MB per km²")
        ok = "ok" if rr["epoch_sdk_ms"] <= 5 else "OVER BUDGET"
        print(f"one on-device epoch ({rr['epoch_satellites']} satellites, 30 m radius, "
              f"{rr['epoch_candidates']} candidates, warm cache)")
        print(f"  Client.match(offline)   {rr['epoch_sdk_ms']:8.2f} ms  (budget 5 ms: {ok})")
        print(f"  core match_epoch        {rr['epoch_core_ms']:8.2f} ms  (baseline; SDK/core = {rr['sdk_over_core']:.2f}×)")
    (args.out / "client.json").write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
