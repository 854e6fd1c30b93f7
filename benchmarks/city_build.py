"""Whole-city build on Dask distributed: the 10× synthetic city on a ``LocalCluster``, and extrapolations.

Builds ``synthetic_city(seed=0, size_m=1265)`` (the "area × 10" city) with ``build_archive(...,
scheduler=ADDRESS)`` on a ``distributed.LocalCluster`` (``--workers`` processes × 1 thread, a memory
limit per worker); every task stages its tile to the staging area and returns only a small
``TileResult``, the archive is packed once at the end. Reports wall time, CPU seconds (the workers'
``getrusage`` through ``client.run``, minus what they had used before the build, plus the submitting
process's own), peak and sampled RSS per worker (bounded memory: RSS should not grow with the tiles
done), tiles, outdoor points, archive bytes and bytes per boundary, µs of CPU per outdoor point. In the
**same run**: the same build on the local process pool (``workers=N``, no Dask) for the ratio, and
the 400 m city on the pool for the growth of the per-point cost with the city's size.

Then extrapolates to 100 km² (10⁸ grid points at 1 m) and to 10⁸ outdoor points, in CPU-hours and
archive GB, from the measured per-point costs, printing every assumption: (a) flat (per-point cost
and bytes as measured at 1,265 m), (b) with the per-point cost growing with the area as it did from
400 m to 1,265 m in this run (a power law in area; a grid city's street-axis view corridors are the
worst case for that growth).

Usage: ``python benchmarks/city_build.py [--workers 2] [--memory-limit 1GiB] [--size-m 1265]
[--no-baseline]``. The machine may be shared: the load average is printed at the start and the end.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path


def _worker_usage() -> dict[str, float]:
    """Run on each Dask worker: its CPU seconds, peak and current RSS [MB], pid.

    The peak is ``VmHWM`` of ``/proc/self/status`` (this process's own address space), not
    ``ru_maxrss``: on Linux that survives fork + exec, so a spawned worker would report its parent's peak."""
    import os as _os
    import resource as _resource

    r = _resource.getrusage(_resource.RUSAGE_SELF)
    kb = {}
    with open("/proc/self/status") as f:
        for ln in f:
            if ln.startswith(("VmHWM:", "VmRSS:")):
                kb[ln.split(":")[0]] = float(ln.split()[1])
    return {
        "pid": float(_os.getpid()),
        "cpu_s": r.ru_utime + r.ru_stime,
        "maxrss_mb": kb["VmHWM"] / 1024.0,
        "rss_mb": kb["VmRSS"] / 1024.0,
    }


def _worker_warm_up() -> None:
    """Run on each Dask worker before the build: import the worker and load numba's cached kernel (a fixed
    cost per worker process, reported apart from the build)."""
    from shadowmatch.worker.build import _warm_up

    _warm_up()


def _self_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def dask_build(model, workers: int, memory_limit: str, sample_every: int, kill_after: int = 0) -> dict:
    """The build on a LocalCluster, measured from the workers. ``kill_after`` > 0: SIGKILL a busy worker once
    that many tiles are done (its nanny restarts it; its lost tasks rerun). CPU: the workers' (``getrusage`` through ``client.run``), their
    nannies' and this process's (the ``LocalCluster`` scheduler runs in it)."""
    from distributed import Client, LocalCluster

    from shadowmatch.worker.build import build_archive

    with tempfile.TemporaryDirectory(prefix="sm-city-dask-") as d, LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, memory_limit=memory_limit, dashboard_address=None
    ) as cluster, Client(cluster) as client:
        start = client.run(_worker_usage)
        client.run(_worker_warm_up)
        before = client.run(_worker_usage)
        client.run(_worker_usage, nanny=True)  # the first call's unpickling and imports are not the build's
        nanny_before = client.run(_worker_usage, nanny=True)
        warm_cpu = sum(before[a]["cpu_s"] - start[a]["cpu_s"] for a in before)
        samples: list[tuple[int, dict[str, dict[str, float]]]] = []
        done = [0]
        task_s = [0.0]
        killed: list[str] = []

        def on_result(r) -> None:
            done[0] += 1
            task_s[0] += r.seconds
            if kill_after and done[0] >= kill_after and not killed:
                busy = sorted(a for a, ts in client.processing().items() if ts and a in before)
                if busy:
                    os.kill(int(before[busy[0]]["pid"]), signal.SIGKILL)
                    killed.append(busy[0])
            if done[0] % sample_every == 0:
                samples.append((done[0], client.run(_worker_usage)))

        out = Path(d) / "city.pmtiles"
        c0 = _self_cpu_s()
        t0 = time.perf_counter()
        rep = build_archive(model, out, scheduler=cluster.scheduler_address, progress=False, staging=str(Path(d) / "stage"),
                            on_result=on_result)
        wall = time.perf_counter() - t0
        self_cpu = _self_cpu_s() - c0
        digest = hashlib.sha256(out.read_bytes()).hexdigest()
        after = client.run(_worker_usage)
        nanny_after = client.run(_worker_usage, nanny=True)
        # The nannies (one per worker: they watch its memory) count too; a restarted worker keeps its nanny.
        nanny_cpu = sum(nanny_after[a]["cpu_s"] - nanny_before.get(a, {}).get("cpu_s", 0.0) for a in nanny_after)
        lost = set(before) - set(after)
        if lost:
            print(f"  warning: workers {sorted(lost)} restarted during the build: their CPU is not counted")
        # A worker that replaced a killed one counts from its start (its warm-up included).
        worker_cpu = sum(after[a]["cpu_s"] - before.get(a, {}).get("cpu_s", 0.0) for a in after)
    per_worker = []
    for a in sorted(after):
        traj = [s[a]["rss_mb"] for _, s in samples if a in s]
        per_worker.append({
            "addr": a, "start_rss_mb": before.get(a, {}).get("rss_mb", float("nan")),
            "peak_rss_mb": after[a]["maxrss_mb"], "end_rss_mb": after[a]["rss_mb"],
            "sampled_rss_mb": traj,
            "cpu_s": after[a]["cpu_s"] - before.get(a, {}).get("cpu_s", 0.0),
        })
    return {"rep": rep, "wall_s": wall, "cpu_s": worker_cpu + nanny_cpu + self_cpu, "worker_cpu_s": worker_cpu,
            "nanny_cpu_s": nanny_cpu,
            "self_cpu_s": self_cpu, "workers": per_worker, "sha256": digest, "warm_up_cpu_s": warm_cpu, "task_s": task_s[0], "killed": killed, "samples": [n for n, _ in samples]}


def local_build(model, workers: int) -> dict:
    """The same build on the local process pool: CPU = self + (waited-for) children."""
    from shadowmatch.worker.build import build_archive

    with tempfile.TemporaryDirectory(prefix="sm-city-pool-") as d:
        c0, k0 = _self_cpu_s(), _children_cpu_s()
        t0 = time.perf_counter()
        out = Path(d) / "city.pmtiles"
        task_s = [0.0]
        rep = build_archive(model, out, workers=workers, progress=False,
                            on_result=lambda r: task_s.__setitem__(0, task_s[0] + r.seconds))
        wall = time.perf_counter() - t0
        cpu = (_self_cpu_s() - c0) + (_children_cpu_s() - k0)
        digest = hashlib.sha256(out.read_bytes()).hexdigest()
    return {"rep": rep, "wall_s": wall, "cpu_s": cpu, "sha256": digest, "task_s": task_s[0]}


def line(label: str, r: dict) -> str:
    rep = r["rep"]
    us = 1e6 * r["cpu_s"] / rep.n_outdoor
    return (f"{label:<30} tiles {rep.n_tiles:4d}  grid {rep.n_points:>10,}  outdoor {rep.n_outdoor:>10,}  "
            f"wall {r['wall_s']:7.1f} s  CPU {r['cpu_s']:7.1f} s  {us:5.1f} µs CPU/outdoor pt  "
            f"archive {rep.archive_bytes:>11,} B  {rep.archive_bytes / rep.n_outdoor:5.2f} B/pt all-in  "
            f"{rep.bytes_per_boundary:5.2f} B/boundary (payload); tasks' own wall time summed {r['task_s']:.1f} s, "
            f"tiles taken from the staging area {rep.cached_tiles}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--memory-limit", default="1GiB", help="Dask memory limit per worker (default 1GiB)")
    ap.add_argument("--size-m", type=float, default=1265.0, help="side of the synthetic city [m] (default 1265: area × 10)")
    ap.add_argument("--small-m", type=float, default=400.0, help="the small city for the growth baseline [m]")
    ap.add_argument("--no-baseline", action="store_true", help="skip the same-run process-pool builds")
    ap.add_argument("--pool-first", action="store_true", help="run the process-pool baseline before the Dask build")
    ap.add_argument("--kill-worker-after", type=int, default=0,
                    help="also build once more on Dask and SIGKILL a busy worker after N tiles (0: skip)")
    ap.add_argument("--sample-every", type=int, default=25, help="sample the workers' RSS every N tiles")
    args = ap.parse_args()

    from shadowmatch.worker.build import _warm_up
    from shadowmatch.worker.synthetic import synthetic_city

    print(f"city_build: {args.workers} Dask workers × 1 thread, memory limit {args.memory_limit} each, "
          f"{os.cpu_count()} CPUs, load average {' '.join(f'{v:.2f}' for v in os.getloadavg())} (1/5/15 min)",
          flush=True)
    _warm_up()  # numba's cache filled once, so neither build pays a compile
    model = synthetic_city(seed=0, size_m=args.size_m).model
    print(f"model: synthetic city {args.size_m:.0f} m × {args.size_m:.0f} m, {len(model.buildings)} buildings", flush=True)

    pool = small = None
    if args.pool_first and not args.no_baseline:
        pool = local_build(model, args.workers)
        print(line(f"process pool ×{args.workers} (same run)", pool), flush=True)
    dk = dask_build(model, args.workers, args.memory_limit, args.sample_every)
    print(line(f"Dask LocalCluster ×{args.workers}", dk), flush=True)
    print(f"  CPU: workers {dk['worker_cpu_s']:.1f} s + nannies {dk['nanny_cpu_s']:.1f} s + submitting process (plan, "
          f"scheduler, pack) {dk['self_cpu_s']:.1f} s; "
          f"not counted: the workers' warm-up before the build (imports, numba cache load) {dk['warm_up_cpu_s']:.1f} s "
          f"for {args.workers} workers")
    for w in dk["workers"]:
        traj = ", ".join(f"{v:.0f}" for v in w["sampled_rss_mb"])
        print(f"  worker {w['addr']}: CPU {w['cpu_s']:.1f} s, RSS after warm-up {w['start_rss_mb']:.0f} MB, "
              f"peak {w['peak_rss_mb']:.0f} MB, end {w['end_rss_mb']:.0f} MB; sampled every {args.sample_every} "
              f"tiles done: [{traj}] MB")
    print(f"  submitting process peak RSS {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB", flush=True)

    if not args.no_baseline:
        if pool is None:
            pool = local_build(model, args.workers)
            print(line(f"process pool ×{args.workers} (same run)", pool), flush=True)
        print(f"  Dask / pool: wall × {dk['wall_s'] / pool['wall_s']:.2f}, CPU × {dk['cpu_s'] / pool['cpu_s']:.2f}; "
              f"archives {'byte-identical' if dk['sha256'] == pool['sha256'] else 'DIFFER'} (SHA-256)", flush=True)
        small = local_build(synthetic_city(seed=0, size_m=args.small_m).model, args.workers)
        print(line(f"pool ×{args.workers}, {args.small_m:.0f} m city", small), flush=True)

    if args.kill_worker_after:
        kd = dask_build(model, args.workers, args.memory_limit, 10**9, kill_after=args.kill_worker_after)
        print(line(f"Dask, a worker SIGKILLed after {args.kill_worker_after} tiles", kd), flush=True)
        print(f"  killed {kd['killed'] or 'none (no busy worker)'}; archive "
              f"{'byte-identical to the unbroken Dask build' if kd['sha256'] == dk['sha256'] else 'DIFFERS'} (SHA-256); "
              f"CPU excludes the killed process's", flush=True)

    # ---- extrapolation ----------------------------------------------------------------------------
    rep = dk["rep"]
    us_pt = 1e6 * dk["cpu_s"] / rep.n_outdoor
    b_pt = rep.archive_bytes / rep.n_outdoor
    outdoor_share = rep.n_outdoor / rep.n_points
    n_side = rep.metadata["points_per_side"]
    spacing_m = rep.metadata["grid_spacing_m"]
    tile_km2 = (n_side * spacing_m) ** 2 / 1e6
    area_km2 = (args.size_m / 1000.0) ** 2
    cpu_tile_s = dk["cpu_s"] / (rep.n_points / n_side**2)
    growth = None
    if small is not None:
        us_small = 1e6 * small["cpu_s"] / small["rep"].n_outdoor
        us_big_pool = 1e6 * pool["cpu_s"] / pool["rep"].n_outdoor
        growth = math.log(us_big_pool / us_small) / math.log(area_km2 / (args.small_m / 1000.0) ** 2)
    print("\nextrapolation (assumptions):")
    print(f"  measured at {args.size_m:.0f} m on Dask: {us_pt:.1f} µs CPU per outdoor point, {cpu_tile_s:.2f} CPU-s per "
          f"planned tile ({n_side}×{n_side} points, {tile_km2 * 1e6:,.0f} m²), outdoor share {outdoor_share:.3f}, "
          f"{b_pt:.2f} archive bytes per outdoor point (payload {rep.bytes_per_boundary:.2f} B/boundary + index, metadata)")
    if growth is not None:
        print(f"  growth of the per-point CPU with the area (pool, same run, {args.small_m:.0f} m → {args.size_m:.0f} m): "
              f"× {us_big_pool / us_small:.2f} for area × {area_km2 / (args.small_m / 1000) ** 2:.1f}: "
              f"∝ area^{growth:.3f}")
    print("  1 m spacing, 360 bins, zstd-9, the synthetic city's building density and outdoor share; "
          "bytes per point held flat (they grew 13.0 → 16.6 B/boundary from 400 m to 1,265 m in docs/worker.md)")
    for label, n_out, a_km2 in (
        ("100 km² (10⁸ grid points)", 100.0 / (spacing_m**2 / 1e6) * outdoor_share, 100.0),
        ("10⁸ outdoor points", 1e8, 1e8 / outdoor_share * spacing_m**2 / 1e6),
    ):
        flat_h = n_out * us_pt / 3.6e9
        gb = n_out * b_pt / 1e9
        tiles = a_km2 / tile_km2
        s = (f"  {label:<26} ≈ {a_km2:6.1f} km², {tiles:>9,.0f} tiles, {n_out:.3g} outdoor points: "
             f"flat {flat_h:6.1f} CPU-h")
        if growth is not None:
            s += f", growing ∝ area^{growth:.2f} {flat_h * (a_km2 / area_km2) ** growth:6.1f} CPU-h"
        s += f"; archive ≈ {gb:.2f} GB; on {args.workers} cores ≈ {flat_h / args.workers:.1f} h (flat)"
        print(s)
    print(f"\nload average at the end {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
