"""Build speed: the whole TST model and the Zurich LoD2 sample at 1 m, plus a scaling check.

Prints, per build: grid points, outdoor points, wall time, outdoor points/s, peak memory (this process
and its worker processes, ``resource.getrusage``), bytes per outdoor boundary, and the CPU seconds
(self + workers: on a shared machine wall time depends on the load, CPU time much less); the numba compile time
(cold: empty cache, vs warm: cached); the speed of the brute-force numpy reference on the same points
as a baseline ratio; the time ratio of the synthetic city at two sizes (area × 10); the dense district
(:func:`build_profile.dense_district`) against TST's CPU per point; and Zurich once more on the former fixed
64 m culling grid (the same-run baseline of the grid chosen per tile; tiles must be byte-identical).

Anchor (Wang, Groves & Ziebart 2013): 500 m × 500 m at 1 m spacing estimated at 53 days unoptimised
and under 4 days optimised on a 2.67 GHz CPU. Targets here (2 cores): TST ≤ 10 s wall (exact LoD1
kernel), meshes ≥ 2,000 outdoor points/s, peak memory ≤ 2 GB, 10× area ≈ ≤ 10× time.

Real models (``--source``, default ``tst,zurich,delft,shinjuku``): each is loaded (its CPU timed apart) and
built, and the summary prints for each its CPU per outdoor point and bytes per boundary **against TST's, measured
in the same run**, the loading's share of load + build CPU, and the whole archive's decode speed (elevations, one
core, best of three passes) (Shinjuku: the nine PLATEAU LoD2 tiles,
``tokyo_plateau/shinjuku_lod2_mvt``). A small unreported build runs first (the first build in a process also pays
one-off imports and loads). With other models than TST, TST is built first and once more last, and the ratios are
against the mean of its two CPU figures (its 1–3 s build moves most with the machine's load).

Every build is the default one (tile format 2, the exact runs) unless said otherwise; ``--formats`` also builds
each real model in format 1 (merged runs, that format's default), in format 2 with merged runs, and in format 3
(exact runs; its runs checked equal to the default build's).

With ``--cli`` each real model is also built by the ``shadowmatch build`` command in a subprocess, and its whole
CPU (the command and its workers: interpreter, imports, loading, build, packing) per outdoor point is printed
against TST's, TST built first and last: the measure of a build that the issue uses.

Usage: ``python benchmarks/build_speed.py [--workers 2] [--source tst,zurich,delft,shinjuku] [--skip-scaling]
[--skip-dense] [--skip-grid-baseline] [--baseline-level 19] [--formats] [--cli]``; data from
``$SHADOWMATCH_DATA`` (default ``../shared/data`` beside the repo); skips cleanly without it.
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def data_dir() -> Path:
    from shadowmatch.tools.datapaths import shared_data_dir

    return shared_data_dir(Path(__file__).resolve().parents[1])


def peak_rss_mb() -> float:
    """Peak resident memory [MB] of this process and of its (waited-for) children, whichever is larger."""
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    ch = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(me, ch) / 1024.0


def cpu_s() -> float:
    """User + system CPU seconds of this process and its waited-for children."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def decode_rate(payloads: list[bytes], passes: int = 3) -> float:
    """Boundaries/s decoding every payload's elevations (``decode_tile(p).el_deg``) on one core: CPU time of this
    process, best of ``passes`` (the compiled decoder when numba is installed, as in the worker and the server)."""
    from shadowmatch.core.tiles.tileformat import decode_tile

    if not payloads:
        return 0.0
    n = sum(decode_tile(p).boundaries.n_outdoor for p in payloads)
    _ = decode_tile(payloads[0]).el_deg  # the compiled decoder loaded (or compiled) before the clock starts
    best = 0.0
    for _ in range(passes):
        c0 = time.process_time()
        for p in payloads:
            _ = decode_tile(p).el_deg
        best = max(best, n / max(time.process_time() - c0, 1e-9))
    return best


def run_build(label: str, model, workers: int, zstd_level: int | None = None, cell_m: float | None = None,
              run_tolerance_deg: float | None = None, decode: bool = False, tile_format: int | None = None,
              keep: bool = False) -> dict:
    """One whole build in a temporary folder; ``cell_m`` forces the culling grid (None: the build's own
    choice); ``run_tolerance_deg`` the run merging (None: the build's default; 0: exact runs). The row holds a
    digest of every tile payload (``tiles_sha256``) to compare builds, and with ``decode`` the whole archive's
    decode speed (:func:`decode_rate`, ``decode_per_s``); ``tile_format`` the tiles' format version (None: the build's
    default); with ``keep`` the
    payloads themselves (``payloads``)."""
    import hashlib

    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL, build_archive

    zstd_level = BUILD_ZSTD_LEVEL if zstd_level is None else zstd_level

    with tempfile.TemporaryDirectory(prefix="sm-bench-") as d:
        out = Path(d) / "bench.pmtiles"
        c0 = cpu_s()
        t0 = time.perf_counter()
        extra: dict = {} if run_tolerance_deg is None else {"run_tolerance_deg": run_tolerance_deg}
        if tile_format is not None:
            extra["tile_format"] = tile_format
        rep = build_archive(model, out, workers=workers, progress=False, zstd_level=zstd_level, cell_m=cell_m, **extra)
        wall = time.perf_counter() - t0
        cpu = cpu_s() - c0
        digest = hashlib.sha256()
        reader = ArchiveReader(out)
        payloads = []
        for tile, payload in sorted(reader.iter_payloads(), key=lambda tp: tp[0]):
            digest.update(f"{tile.z}/{tile.x}/{tile.y}".encode())
            digest.update(payload)
            if decode or keep:
                payloads.append(bytes(payload))
        reader.close()
    decode_per_s = decode_rate(payloads) if decode else float("nan")
    row = {
        "label": label,
        "tiles": rep.n_tiles,
        "grid_points": rep.n_points,
        "outdoor_points": rep.n_outdoor,
        "wall_s": wall,
        "outdoor_per_s": rep.n_outdoor / wall,
        "bytes_per_boundary": rep.bytes_per_boundary,
        "archive_mb": rep.archive_bytes / 1e6,
        "peak_mb": peak_rss_mb(),
        "cpu_s": cpu,
        "tiles_sha256": digest.hexdigest(),
        "decode_per_s": decode_per_s,
        "payloads": payloads if keep else [],
    }
    print(
        f"{label:<28} zstd-{zstd_level} tiles {row['tiles']:5d}  grid {row['grid_points']:>10,}  outdoor {row['outdoor_points']:>10,}  "
        f"wall {wall:7.2f} s  {row['outdoor_per_s']:>9,.0f} outdoor pt/s  {row['bytes_per_boundary']:5.1f} B/boundary  "
        f"archive {row['archive_mb']:6.2f} MB  peak mem {row['peak_mb']:6.0f} MB\n"
        f"{'':<28} CPU {cpu:7.2f} s (self + workers): {rep.n_outdoor / cpu:,.0f} outdoor pt per CPU-second; "
        f"on {workers} uncontended cores ≈ {cpu / workers:.2f} s; tiles sha256 {row['tiles_sha256'][:16]}"
        + (f"\n{'':<28} decode, elevations, one core: {decode_per_s:,.0f} boundaries/s over the whole archive" if decode else ""),
        flush=True,
    )
    return row


def cli_build(path: Path, workers: int) -> dict:
    """One ``shadowmatch build`` of ``path`` as a command, as the issue measures a build: the CPU (user + sys) of the
    whole process and its workers (interpreter, imports, loading, build, packing; ``RUSAGE_CHILDREN``), its wall time
    and outdoor points."""
    import json

    with tempfile.TemporaryDirectory(prefix="sm-bench-cli-") as d:
        out = Path(d) / "cli.pmtiles"
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "shadowmatch.cli", "build", str(path), "-o", str(out),
                               "--workers", str(workers), "--no-progress", "--json", "-q"],
                              capture_output=True, text=True, check=True)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    rep = json.loads(done.stdout)
    return {"cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime), "sys_s": r1.ru_stime - r0.ru_stime,
            "wall_s": wall, "outdoor_points": int(rep["n_outdoor"])}


def cli_report(sources: list[str], paths: dict[str, Path], labels: dict[str, str], workers: int) -> None:
    """Every real model built by the command (:func:`cli_build`), TST before and after the others: each model's CPU
    per outdoor point against the mean of TST's two runs."""
    names = [n for n in sources if n != "tst" and paths[n].exists()]
    if not paths["tst"].exists():
        return
    runs = {"tst": [cli_build(paths["tst"], workers)]}
    for n in names:
        runs[n] = [cli_build(paths[n], workers)]
    runs["tst"].append(cli_build(paths["tst"], workers))
    t_pt = sum(r["cpu_s"] / r["outdoor_points"] for r in runs["tst"]) / 2
    print(f"\nthe whole `shadowmatch build` command, --workers {workers} (CPU = user + sys of the command and its "
          f"workers; TST run first and last; load average {os.getloadavg()[0]:.1f}):")
    print(f"{'model':36s} {'outdoor':>10s} {'CPU µs/pt':>10s} {'sys µs/pt':>10s} {'× TST':>7s} {'wall s':>8s}")
    for n, rs in runs.items():
        for r in rs:
            pt = r["cpu_s"] / r["outdoor_points"]
            print(f"{labels[n]:36s} {r['outdoor_points']:10,d} {1e6 * pt:10.1f} "
                  f"{1e6 * r['sys_s'] / r['outdoor_points']:10.1f} {pt / t_pt:7.2f} {r['wall_s']:8.1f}", flush=True)


def formats_report(name: str, model, workers: int, row: dict) -> None:
    """The default build (``row``: format 2, exact runs) against format 1 (its default merged runs), format 2 with
    merged runs and format 3 (exact runs) on one model: bytes per boundary and build CPU, and the decode speed of the
    four whole archives taken in turns (two rounds, best of three passes each); format 3's runs checked equal to the
    default's."""
    from shadowmatch.worker.runmerge import DEFAULT_TOL_EL_DEG

    v1 = run_build(f"{name}, format 1", model, workers, tile_format=1, keep=True)
    v2m = run_build(f"{name}, format 2, merged runs", model, workers, tile_format=2, run_tolerance_deg=DEFAULT_TOL_EL_DEG,
                    keep=True)
    v3 = run_build(f"{name}, format 3", model, workers, tile_format=3, keep=True)
    if not _same_runs(v3["payloads"], row["payloads"]):
        raise SystemExit(f"{name}: the format 3 build's runs are not the default build's")
    rates: dict[str, list[float]] = {"1": [], "2m": [], "2": [], "3": []}
    for _ in range(2):
        for key, r in (("1", v1), ("2m", v2m), ("2", row), ("3", v3)):
            rates[key].append(decode_rate(r["payloads"]))
    b1 = v1["bytes_per_boundary"]
    print(f"  {name}: default (format 2, exact runs) {row['bytes_per_boundary']:.2f} B per boundary "
          f"({row['bytes_per_boundary'] / b1:.2f}× format 1's {b1:.2f}), format 2 merged {v2m['bytes_per_boundary']:.2f} "
          f"({v2m['bytes_per_boundary'] / b1:.2f}×); build CPU {row['cpu_s'] / v1['cpu_s']:.2f}× / "
          f"{v2m['cpu_s'] / v1['cpu_s']:.2f}× format 1's", flush=True)
    print(f"  {name} decode, elevations, one core, whole archives in turns: format 1 "
          + " / ".join(f"{v:,.0f}" for v in rates["1"]) + " /s; default (format 2, exact runs) "
          + " / ".join(f"{v:,.0f}" for v in rates["2"]) + " /s ("
          + " / ".join(f"{a / b:.2f}×" for a, b in zip(rates["2"], rates["1"], strict=True)) + "); format 2 merged "
          + " / ".join(f"{v:,.0f}" for v in rates["2m"]) + " /s ("
          + " / ".join(f"{a / b:.2f}×" for a, b in zip(rates["2m"], rates["1"], strict=True)) + ")", flush=True)
    b2 = row["bytes_per_boundary"]
    print(f"  {name}: format 3 {v3['bytes_per_boundary']:.2f} B per boundary ({v3['bytes_per_boundary'] / b2:.2f}× the "
          f"default's), build CPU {v3['cpu_s'] / row['cpu_s']:.2f}× the default's; decode "
          + " / ".join(f"{v:,.0f}" for v in rates["3"]) + " /s ("
          + " / ".join(f"{a / b:.2f}×" for a, b in zip(rates["3"], rates["2"], strict=True)) + " the default's)",
          flush=True)
    row["formats"] = {"B_v1": b1, "B_v2_merged": v2m["bytes_per_boundary"], "decode": max(rates["2"]),
                      "decode_v1": max(rates["1"]), "decode_v2_merged": max(rates["2m"]),
                      "B_v3": v3["bytes_per_boundary"], "decode_v3": max(rates["3"]),
                      "cpu_v3_per_default": v3["cpu_s"] / row["cpu_s"]}
    row["payloads"] = []


def _same_runs(a: list[bytes], b: list[bytes]) -> bool:
    """Whether two builds' payloads (in the same tile order) hold the same runs."""
    import numpy as np

    from shadowmatch.core.tiles.tileformat import _read_boundaries

    if len(a) != len(b):
        return False
    for pa, pb in zip(a, b, strict=True):
        ta, tb = _read_boundaries(pa), _read_boundaries(pb)
        if ta.tile != tb.tile or not all(np.array_equal(getattr(ta, k), getattr(tb, k))
                                         for k in ("run_counts", "run_lengths", "run_edges", "edges_m")):
            return False
    return True


_COMPILE = """
import time, numpy as np
t0 = time.perf_counter()
from shadowmatch.worker.edgesets import EdgeSet
from shadowmatch.worker.skymask import skymask
t1 = time.perf_counter()
es = EdgeSet(np.array([[1.0, -1.0, 5.0, 1.0, 1.0, 5.0]]), np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1, bool))
skymask(np.zeros(1), np.zeros(1), np.zeros(1), es, 8)
print(t1 - t0, time.perf_counter() - t1)
"""


def compile_times() -> tuple[float, float]:
    """(cold, warm) seconds to the first kernel result in a fresh process: empty numba cache vs cached."""
    env = dict(os.environ)
    out = []
    with tempfile.TemporaryDirectory(prefix="sm-numba-") as d:
        for cache in (d, None):
            e = dict(env)
            if cache:
                e["NUMBA_CACHE_DIR"] = cache
            r = subprocess.run([sys.executable, "-c", _COMPILE], capture_output=True, text=True, env=e, check=True)
            out.append(float(r.stdout.split()[1]))
    return out[0], out[1]


def baseline_ratio(model, n_points: int = 150) -> tuple[float, float]:
    """(kernel outdoor points/s, brute-force reference points/s) on the same TST points, one core."""
    import numpy as np

    from shadowmatch.core.tiles.edges import brute_force_bin_edges
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, edges_to_tile, plan_tiles, tile_points
    from shadowmatch.worker.skymask import skymask

    fps = Footprints(model)
    scheme, tiles = plan_tiles(model, 1.0, footprints=fps)
    t = tiles[len(tiles) // 2]
    tp = tile_points(model, scheme, t, footprints=fps)
    es = edges_to_tile(edges_to_ecef(model_edges(model), model.origin_lat_deg, model.origin_lon_deg), scheme, t)
    o = np.flatnonzero(tp.outdoor)
    skymask(tp.east_m[o[:2]], tp.north_m[o[:2]], tp.z_m[o[:2]], es, 360)
    t0 = time.perf_counter()
    skymask(tp.east_m[o], tp.north_m[o], tp.z_m[o], es, 360, values=False)
    k = len(o) / (time.perf_counter() - t0)
    s = o[:n_points]
    t0 = time.perf_counter()
    brute_force_bin_edges(tp.east_m[s], tp.north_m[s], tp.z_m[s], es.edges_m, 360)
    b = len(s) / (time.perf_counter() - t0)
    return k, b


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-scaling", action="store_true")
    ap.add_argument("--source", default="tst,zurich,delft,shinjuku",
                    help="real models to build, comma-separated: tst, zurich, delft, shinjuku (TST always: the baseline)")
    ap.add_argument("--baseline-level", type=int, default=19,
                    help="also build TST at this zstd level first (the level before BUILD_ZSTD_LEVEL; 0: skip)")
    ap.add_argument("--scale-sizes", default="400,1265", help="synthetic city sides [m] (default: area × 10)")
    ap.add_argument("--skip-dense", action="store_true", help="skip the dense district (1.2 km, 10–20 m canyons)")
    ap.add_argument("--skip-grid-baseline", action="store_true",
                    help="skip the Zurich build on the former fixed 64 m culling grid (the same-run baseline)")
    ap.add_argument("--formats", "--format-2", action="store_true", dest="formats",
                    help="also build every real model in tile format 1 (its default merged runs) and in format 2 with "
                         "merged runs, against the default build (format 2, exact runs), and decode the three archives "
                         "in turns in this process")
    ap.add_argument("--cli", action="store_true",
                    help="also run `shadowmatch build` of every real model as a command and print its whole CPU per "
                         "outdoor point against TST's (the issue's measure: interpreter, loading and workers included)")
    ap.add_argument("--exact-runs-too", action="store_true",
                    help="also build every real model with the exact runs (--run-tolerance-deg 0), the baseline of the "
                         "run merging's bytes and CPU")
    args = ap.parse_args()
    d = data_dir()
    tst = d / "hk_tst/model/demo_HK_TST_fix.kml"
    zurich = d / "cityjson/zurich_subset_lod2.json"
    print(f"build_speed: {args.workers} workers, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}, "
          f"data {d}")
    cold, warm = compile_times()
    print(f"numba kernel: first result after {cold:.2f} s cold (empty cache), {warm:.2f} s warm (cache=True)")

    from shadowmatch.worker.loaders import load_model

    sources = [v for v in args.source.split(",") if v]
    paths = {"tst": tst, "zurich": zurich, "delft": d / "cityjson/delft.json",
             "shinjuku": d / "tokyo_plateau/shinjuku_lod2_mvt"}
    labels = {"tst": "TST KML LoD1 (exact prisms)", "zurich": "Zurich CityJSON LoD2 (mesh)",
              "delft": "Delft CityJSON LoD1", "shinjuku": "Shinjuku PLATEAU LoD2 MVT, 9 tiles"}
    bad = [v for v in sources if v not in paths]
    if bad:
        raise SystemExit(f"unknown --source {bad} (valid: {', '.join(paths)})")
    if "tst" not in sources:
        sources.insert(0, "tst")  # the baseline of every ratio, measured in the same run
    import shapely  # noqa: F401 - imported before the loads are timed

    import shadowmatch.worker.loaders.vectortiles  # noqa: F401
    from shadowmatch.worker.synthetic import synthetic_city

    # A small build first, not reported: the first build in a process also pays one-off imports and loads (1–8 µs per
    # point more than the same TST build run again), which would land on TST, the baseline of every ratio.
    warm = run_build("warm-up (not measured)", synthetic_city(seed=0, size_m=150.0).model, args.workers)
    print(f"warm-up build: {warm['cpu_s']:.2f} CPU-s, not counted", flush=True)
    rows = []
    real: dict[str, dict] = {}
    for name in sources:
        path = paths[name]
        if not path.exists():
            print(f"skip {name}: {path} not found")
            continue
        c0 = cpu_s()
        model = load_model(path)
        load_cpu = cpu_s() - c0
        if name == "tst" and args.baseline_level:  # the same build at the former zstd level, in the same run
            run_build(f"TST KML, zstd-{args.baseline_level} (before)", model, args.workers, args.baseline_level)
        if name == "zurich" and not args.skip_grid_baseline:  # the former fixed 64 m grid, in the same run
            zb = run_build("Zurich, the former 64 m grid", model, args.workers, cell_m=64.0)
        if args.exact_runs_too:
            ex = run_build(f"{name}, exact runs", model, args.workers, run_tolerance_deg=0.0)
        row = run_build(labels[name], model, args.workers, decode=True, keep=args.formats)
        row["load_cpu_s"] = load_cpu
        if args.formats:
            formats_report(name, model, args.workers, row)
        if args.exact_runs_too:
            print(f"  run merging (default) / exact runs: {row['bytes_per_boundary']:.2f} / {ex['bytes_per_boundary']:.2f} "
                  f"B per boundary ({row['bytes_per_boundary'] / ex['bytes_per_boundary']:.2f}×), CPU "
                  f"{row['cpu_s'] / ex['cpu_s']:.2f}×", flush=True)
        rows.append(row)
        real[name] = row
        print(f"  loading: {load_cpu:.2f} CPU-s, {100 * load_cpu / (load_cpu + row['cpu_s']):.1f} % of load + build",
              flush=True)
        if name == "zurich" and not args.skip_grid_baseline:
            print(f"  Zurich: CPU {row['cpu_s'] / zb['cpu_s']:.2f}× the 64 m grid's, wall {row['wall_s'] / zb['wall_s']:.2f}×; "
                  f"tiles {'byte-identical' if row['tiles_sha256'] == zb['tiles_sha256'] else 'DIFFERENT'}")
        if name == "tst":
            k, b = baseline_ratio(model)
            print(f"  kernel {k:,.0f} outdoor pt/s on one core vs brute-force numpy reference {b:,.0f} pt/s: "
                  f"{k / b:,.0f}× faster")
            share = row["outdoor_points"] / row["grid_points"]
            per_500 = 250_000 * share / row["outdoor_per_s"]
            print(f"  2013 anchor: 500 m × 500 m at 1 m (~{250_000 * share:,.0f} outdoor points at TST's outdoor share) "
                  f"≈ {per_500:.1f} s here vs 53 days unoptimised / < 4 days optimised (2013)")
    if "tst" in real:
        t = real["tst"]
        t_pt = t["cpu_s"] / t["outdoor_points"]
        again = ""
        if len(real) > 1:  # TST's short build is the noisiest figure: built again last, the baseline is the mean
            t2 = run_build("TST KML LoD1, again (the baseline, last)", load_model(paths["tst"]), args.workers)
            t2_pt = t2["cpu_s"] / t2["outdoor_points"]
            again = (f"; TST's CPU per point {1e6 * t_pt:.1f} µs first and {1e6 * t2_pt:.1f} µs last, "
                     f"× TST against their mean")
            t_pt = 0.5 * (t_pt + t2_pt)
        print(f"\nreal models against TST in this run (load average {os.getloadavg()[0]:.1f}; CPU = user + sys of the "
              f"whole build, self + workers{again}):")
        print(f"{'model':36s} {'outdoor':>10s} {'CPU µs/pt':>10s} {'× TST':>7s} {'B/boundary':>11s} {'× TST':>7s} "
              f"{'wall s':>8s} {'load % CPU':>10s} {'decode /s':>10s}"
              + (f" {'v1 B/bnd':>9s} {'v2 merged':>9s} {'v1 dec /s':>10s} {'v2m dec /s':>10s} {'v3 B/bnd':>9s} "
                 f"{'v3 dec /s':>10s} {'v3 CPU ×':>8s}" if args.formats else ""))
        for name, r in real.items():
            pt = r["cpu_s"] / r["outdoor_points"]
            print(f"{labels[name]:36s} {r['outdoor_points']:10,d} {1e6 * pt:10.1f} {pt / t_pt:7.2f} "
                  f"{r['bytes_per_boundary']:11.1f} {r['bytes_per_boundary'] / t['bytes_per_boundary']:7.2f} "
                  f"{r['wall_s']:8.1f} {100 * r['load_cpu_s'] / (r['load_cpu_s'] + r['cpu_s']):10.1f} "
                  f"{r['decode_per_s']:10,.0f}"
                  + (f" {r['formats']['B_v1']:9.2f} {r['formats']['B_v2_merged']:9.2f} {r['formats']['decode_v1']:10,.0f} "
                     f"{r['formats']['decode_v2_merged']:10,.0f} {r['formats']['B_v3']:9.2f} "
                     f"{r['formats']['decode_v3']:10,.0f} {r['formats']['cpu_v3_per_default']:8.2f}"
                     if "formats" in r else ""))
        print("targets: Shinjuku CPU per point ≤ 3.0× TST (goal 1.5×), bytes per boundary ≤ 20 (goal 14) on every "
              "real model, loading ≤ 10 % of the build's CPU on Shinjuku, decode ≥ 300,000 boundaries/s on every "
              "real model (elevations, one core, the whole archive)")
    if args.cli:
        cli_report(sources, paths, labels, args.workers)
    if not args.skip_scaling:
        sizes = [float(v) for v in args.scale_sizes.split(",")]
        srows = [run_build(f"synthetic {s:.0f} m × {s:.0f} m", synthetic_city(seed=0, size_m=s).model, args.workers)
                 for s in sizes]
        a, b = srows[0], srows[-1]
        print(
            f"scaling: area × {(sizes[-1] / sizes[0]) ** 2:.1f}, outdoor points × {b['outdoor_points'] / a['outdoor_points']:.1f}, "
            f"time × {b['wall_s'] / a['wall_s']:.1f} (CPU × {b['cpu_s'] / a['cpu_s']:.1f}), CPU per outdoor point × "
            f"{(b['cpu_s'] / b['outdoor_points']) / (a['cpu_s'] / a['outdoor_points']):.2f}"
        )
    if not args.skip_dense:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from build_profile import dense_district

        drow = run_build("dense district 1.2 km", dense_district(), args.workers)
        tst_rows = [r for r in rows if r["label"].startswith("TST KML LoD1")]
        per_pt = drow["cpu_s"] / drow["outdoor_points"]
        vs = (f"; CPU per outdoor point {per_pt / (tst_rows[0]['cpu_s'] / tst_rows[0]['outdoor_points']):.2f}× TST's "
              f"(target ≤ 1.5)" if tst_rows else "")
        print(f"dense district: wall {drow['wall_s']:.1f} s on {args.workers} workers (target ≤ 60 s), "
              f"≈ {drow['cpu_s'] / args.workers:.1f} s on {args.workers} uncontended cores{vs}")
    print(f"peak memory (self or children) {peak_rss_mb():.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
