"""A server worker's memory with its decoded-tile cache full: unbounded (as before) vs the byte budget; and
the memory and time of ``/v1/match/batch`` with the defaults (smoother + self-calibration) for batches of 60,
300 and 3,600 epochs.

::

    python benchmarks/serve_memory.py                    # 8 × 8 tiles, SHADOWMATCH_CACHE_MB default and unbounded
    python benchmarks/serve_memory.py --cache-mb 64,128  # other budgets
    python benchmarks/serve_memory.py --batch 60,300,3600   # batches of the real drive (needs ../shared/data)

Batches: the real Tsim Sha Tsui drive (``hk_tst/drive_2019``) as a phone sending NMEA would give it (azimuth,
elevation, C/N0, the receiver's fix and velocity: no pseudoranges), from the epoch the car enters the archive;
3,600 epochs repeat the drive (the batch limit). One worker, ``SHADOWMATCH_CACHE_MB`` at its default; printed:
the worker's peak RSS (VmHWM) after each batch, the request's wall time, the fixes per quality level. Targets
(the bounded-service issue): 60 epochs ≤ 500 MB and ≤ 10 s; 3,600 epochs ≤ 1 GB.

An 8 × 8-tile archive at 1 m spacing (71 × 71 points, 360 azimuth bins: the tiles of ``benchmarks/load.py``
repeated over the grid), cached in the temp folder. For each setting, ``shadowmatch serve`` runs one worker (one process, so its RSS
is the worker's) and gets ``POST /v1/match`` at the centre of every tile, twice over (64 tiles, each decoded
and matched: the cache of 64 tiles is full), then every tile's centre again in a random order: the
latency of matches that hit the cache and of those that must decode their tiles again. Printed: RSS after
start-up, at the end and its peak (VmHWM), and the match latencies, with the unbounded cache (the old
behaviour, ``SHADOWMATCH_CACHE_MB`` = 10⁶) as the same-run baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.load import epoch_body  # noqa: E402

from shadowmatch.server.launch import start_server  # noqa: E402


def build_archive(cache_dir: Path, n: int) -> Path:
    """N × N tiles: the 2 × 2 tiles of ``benchmarks/load.py`` repeated over the grid (each payload decoded and
    encoded again for its new tile id: real tiles, built in seconds rather than the ~10 min a brute-force build
    of an N × N street takes)."""
    import dataclasses

    from benchmarks.load import build_archive as build_2x2

    from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter
    from shadowmatch.core.tiles.tileformat import _read_boundaries, encode_tile
    from shadowmatch.core.tiles.tiling import TileId

    path = cache_dir / f"bench-1m-{n}x{n}-v1.pmtiles"
    if path.exists():
        return path
    t0 = time.perf_counter()
    src = build_2x2(cache_dir)
    with ArchiveReader(src) as r:
        base = r.tile_ids()
        x0 = min(t.x for t in base) - (n - 2) // 2
        y0 = min(t.y for t in base) - (n - 2) // 2
        tbs = {(t.x % 2, t.y % 2): _read_boundaries(r.get_payload(t) or b"") for t in base}
        meta = dict(r.metadata)
        scheme = r.scheme
    tiles = [TileId(base[0].z, x0 + i, y0 + j) for j in range(n) for i in range(n)]
    w0, _, _, n0 = scheme.tile_bounds(tiles[0])
    _, s1, e1, _ = scheme.tile_bounds(tiles[-1])
    meta.update(bounds=[w0, s1, e1, n0], build_id=f"bench-1m-{n}", name=f"benchmark street, 1 m, {n}x{n}")
    with ArchiveWriter(path, meta) as w:
        for t in tiles:
            tb = dataclasses.replace(tbs[(t.x % 2, t.y % 2)], tile=t)
            w.add_tile(t, encode_tile(tb, level=3))
    print(f"built {path.name} in {time.perf_counter() - t0:.1f} s", flush=True)
    return path


def rss_mb(pid: int) -> tuple[float, float]:
    """(VmRSS, VmHWM) of a process [MiB]."""
    vals = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        k, _, v = line.partition(":")
        if k in ("VmRSS", "VmHWM"):
            vals[k] = int(v.split()[0]) / 1024
    return vals["VmRSS"], vals["VmHWM"]


def body_at(lon: float, lat: float) -> str:
    b = json.loads(epoch_body([lon, lat, lon, lat]))
    b["config"] = {"radius_m": 20.0}
    return json.dumps(b)


def q(xs: list[float], p: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(p * len(s)))]


def run(archive: Path, cache_mb: float, centres: list[tuple[float, float]]) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env["SHADOWMATCH_CACHE_MB"] = repr(cache_mb)
    sp = start_server({"bench": archive}, env=env, new_session=True, timeout_s=120.0,
                      serve_args=["--workers", "1", "--no-access-log", "--log-format", "text"])
    try:
        start, _ = rss_mb(sp.proc.pid)
        with httpx.Client(base_url=sp.url, timeout=60) as c:
            lat_first: list[float] = []
            for lon, lat in centres * 2:
                t0 = time.perf_counter()
                r = c.post("/v1/match", content=body_at(lon, lat), headers={"content-type": "application/json"})
                lat_first.append((time.perf_counter() - t0) * 1e3)
                assert r.status_code == 200, r.text
            full, _ = rss_mb(sp.proc.pid)
            order = list(centres)
            random.Random(1).shuffle(order)
            lat_rand = []
            for lon, lat in order:
                t0 = time.perf_counter()
                r = c.post("/v1/match", content=body_at(lon, lat), headers={"content-type": "application/json"})
                lat_rand.append((time.perf_counter() - t0) * 1e3)
                assert r.status_code == 200, r.text
            metrics = c.get("/metrics").text
        end, peak = rss_mb(sp.proc.pid)
    finally:
        sp.stop(timeout_s=20)
    hits = sum(float(ln.split()[-1]) for ln in metrics.splitlines() if ln.startswith("shadowmatch_tile_cache_hits_total"))
    miss = sum(float(ln.split()[-1]) for ln in metrics.splitlines()
               if ln.startswith("shadowmatch_tile_cache_misses_total"))
    return {"start": start, "full": full, "end": end, "peak": peak, "p50_rand": q(lat_rand, 0.5),
            "p99_rand": q(lat_rand, 0.99), "p50_all": q(lat_first, 0.5), "hits": hits, "misses": miss}


def drive_batches(cache: Path, lengths: list[int]) -> tuple[Path, dict[int, str]] | None:
    """The TST archive and, per length, the JSON body of a batch of the drive's epochs without pseudoranges."""
    from datetime import timedelta

    from shadowmatch.tools.datapaths import shared_data_dir

    data = shared_data_dir(REPO)
    d = data / "hk_tst" / "drive_2019"
    kml = data / "hk_tst" / "model" / "demo_HK_TST_fix.kml"
    if not (d / "COM3_190428_124409.obs").exists() or not kml.exists():
        print(f"skipped: the drive or the TST model is not under {data}")
        return None
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.worker.build import build_archive
    from shadowmatch.worker.loaders import load_model

    archive = cache / "hk_tst.pmtiles"
    if not archive.exists():
        build_archive(load_model(kml), archive, progress=False)
    eps = read_observations([d / "COM3_190428_124409.obs"], nav=[d / "hksc1180.19n", d / "hksc1180.19b"])
    start = next(i for i, e in enumerate(eps) if e.utc.strftime("%H:%M:%S") >= "12:56:51")  # enters the archive
    eps = eps[start:]
    nmea_like = [e.model_copy(update={"satellites": [s.model_copy(update={
        "pseudorange_m": None, "pr_corrected_m": None, "sat_ecef_m": None, "range_rate_mps": None,
        "sat_vel_ecef_mps": None}) for s in e.satellites]}) for e in eps]
    span = (nmea_like[-1].utc - nmea_like[0].utc).total_seconds() + 1.0
    bodies = {}
    for n in lengths:
        out = []
        k = 0
        while len(out) < n:
            for e in nmea_like:
                if len(out) == n:
                    break
                shift = timedelta(seconds=span * k)
                out.append(e.model_copy(update={"utc": e.utc + shift, "gps_millis": (e.gps_millis or 0.0)
                                                + span * k * 1000.0}))
            k += 1
        bodies[n] = json.dumps({"epochs": [json.loads(e.model_dump_json(exclude_none=True)) for e in out]})
    return archive, bodies


def run_batches(archive: Path, bodies: dict[int, str]) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    sp = start_server({"tst": archive}, env=env, new_session=True, timeout_s=120.0,
                      serve_args=["--workers", "1", "--no-access-log", "--log-format", "text"])
    try:
        start, _ = rss_mb(sp.proc.pid)
        print(f"\nworker RSS after start-up {start:.0f} MiB; load average {os.getloadavg()[0]:.1f}")
        print(f"{'epochs':>7}{'body KB':>9}{'wall s':>8}{'peak RSS MiB':>14}{'RSS after':>11}   quality of the fixes")
        with httpx.Client(base_url=sp.url, timeout=1200) as c:
            for n, body in bodies.items():
                t0 = time.perf_counter()
                r = c.post("/v1/match/batch", content=body, headers={"content-type": "application/json"})
                wall = time.perf_counter() - t0
                now, peak = rss_mb(sp.proc.pid)
                if r.status_code != 200:
                    print(f"{n:>7}{len(body) / 1024:>9.0f}{wall:>8.1f}{peak:>14.0f}{now:>11.0f}   HTTP {r.status_code}: "
                          f"{r.text[:200]}")
                    continue
                levels: dict[str, int] = {}
                for f in r.json()["fixes"]:
                    levels[f["quality"]] = levels.get(f["quality"], 0) + 1
                print(f"{n:>7}{len(body) / 1024:>9.0f}{wall:>8.1f}{peak:>14.0f}{now:>11.0f}   "
                      + ", ".join(f"{k} {v}" for k, v in sorted(levels.items())), flush=True)
    finally:
        sp.stop(timeout_s=20)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles-per-side", type=int, default=8, help="archive of N × N tiles (default 8: 64 tiles)")
    ap.add_argument("--cache-mb", default="128", help="budgets to measure [MiB], comma separated (default 128)")
    ap.add_argument("--batch", default=None, help="batch lengths of the real drive instead, e.g. 60,300,3600")
    args = ap.parse_args(argv)
    if args.batch:
        cache = Path(tempfile.gettempdir()) / "shadowmatch-bench"
        cache.mkdir(exist_ok=True)
        got = drive_batches(cache, [int(v) for v in args.batch.split(",")])
        if got is not None:
            run_batches(*got)
        return 0
    cache = Path(tempfile.gettempdir()) / "shadowmatch-bench"
    cache.mkdir(exist_ok=True)
    archive = build_archive(cache, args.tiles_per_side)
    from shadowmatch.core.tiles.archive import ArchiveReader

    with ArchiveReader(archive) as r:
        centres = []
        for t in r.tile_ids():
            w, s, e, n = r.scheme.tile_bounds(t)
            centres.append(((w + e) / 2, (s + n) / 2))
        n_tiles = len(r)
    budgets = [1e6] + [float(v) for v in args.cache_mb.split(",")]
    print(f"archive: {n_tiles} tiles of 71 × 71 points × 360 bins; one worker; /v1/match (20 m) at every tile's "
          f"centre, twice, then once more in random order; load average {os.getloadavg()[0]:.1f}", flush=True)
    rows = []
    for b in budgets:
        rows.append((b, run(archive, b, centres)))
    print()
    print(f"{'SHADOWMATCH_CACHE_MB':<22}{'RSS start':>10}{'full':>8}{'end':>8}{'peak':>8}{'hits':>7}{'misses':>8}"
          f"{'p50 ms':>9}{'p99 ms':>9}   (MiB; latency of the random-order pass)")
    for b, m in rows:
        label = "unbounded (before)" if b >= 1e6 else f"{b:g}"
        print(f"{label:<22}{m['start']:>10.0f}{m['full']:>8.0f}{m['end']:>8.0f}{m['peak']:>8.0f}{m['hits']:>7.0f}"
              f"{m['misses']:>8.0f}{m['p50_rand']:>9.1f}{m['p99_rand']:>9.1f}")
    base = rows[0][1]
    for b, m in rows[1:]:
        print(f"budget {b:g} MiB: worker RSS at the end {m['end']:.0f} MiB = {m['end'] / base['end']:.0%} of the "
              f"unbounded cache's {base['end']:.0f} MiB (target ≤ 300 MB: {'PASS' if m['end'] * 1.048576 <= 300 else 'FAIL'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
