"""Where a build's time goes: per sampled tile, CPU µs per outdoor point in each stage of a task.

Stages (one core, ``time.process_time``): points (grid, terrain, indoor test), edges (model → tile
frame), kernel (``skymask`` as the build runs it), runs (the kernel's runs into ``TileBoundaries``),
encode (``encode_tile`` at the build's zstd level); beside them, in the same run, the kernel without the
warm start and the tile cull and zstd level 19 (the build before this change), and the CPU ratios the
targets name (10× area ≤ 1.2×, dense ≤ 1.5× TST); plus the kernel's work counters per point (cells checked, edges tested, projected,
binned, bin updates) and the number of distinct edges that win a bin of the point.

Usage: ``python benchmarks/build_profile.py [--models tst,syn400,syn1265,dense] [--tiles 12] [--far] [--near 150,300]``.
Models: ``tst`` (the TST KML), ``syn400``/``syn1265`` (the synthetic city at 400 m and 1,265 m:
area × 10), ``dense`` (:func:`dense_district`: 1.2 km × 1.2 km, 10–20 m canyons, 1,389 buildings),
``zurich`` and ``delft`` (the CityJSON samples: LoD2 meshes; LoD1 with finely digitised footprints),
``shinjuku`` (the nine PLATEAU LoD2 vector tiles: 24,179 roof parts as prisms, 146,000 edges).
``edges`` is the model's edges mapped to the tile frame and tile-culled (one compiled pass, as the build does);
``kernel0`` is the kernel without the warm start and the far field.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]


def dense_district() -> Any:
    """The dense stand-in for a real LoD1 district: the synthetic city at 1.2 km with 10–20 m canyons."""
    from shadowmatch.worker.synthetic import synthetic_city

    return synthetic_city(seed=0, size_m=1200.0, block_m=60.0, street_width_m=(10.0, 20.0)).model


def load(name: str) -> Any:
    """A benchmark model by name (see the module docstring); None when its data is missing."""
    from shadowmatch.worker.synthetic import synthetic_city

    if name == "tst":
        from shadowmatch.tools.datapaths import shared_data_dir
        from shadowmatch.worker.loaders import load_model

        p = shared_data_dir(REPO) / "hk_tst/model/demo_HK_TST_fix.kml"
        return load_model(p) if p.exists() else None
    if name in ("zurich", "delft", "shinjuku"):  # real samples: LoD2 meshes, LoD1 footprints, LoD2 roofs as MVT
        from shadowmatch.tools.datapaths import shared_data_dir
        from shadowmatch.worker.loaders import load_model

        p = shared_data_dir(REPO) / {"zurich": "cityjson/zurich_subset_lod2.json", "delft": "cityjson/delft.json",
                                     "shinjuku": "tokyo_plateau/shinjuku_lod2_mvt"}[name]
        return load_model(p) if p.exists() else None
    if name.startswith("syn"):
        return synthetic_city(seed=0, size_m=float(name[3:])).model
    if name == "dense":
        return dense_district()
    raise SystemExit(f"unknown model {name!r}")


def sample_tiles(tiles: list, k: int) -> list:
    """``k`` tiles spread evenly over the build order (deterministic)."""
    if len(tiles) <= k:
        return list(tiles)
    return [tiles[i] for i in np.linspace(0, len(tiles) - 1, k).round().astype(int)]


def near_edges(es: Any, px: Any, py: Any, radius_m: float) -> Any:
    """The edges of ``es`` within ``radius_m`` [m] (horizontally) of the box around the points ``px, py``: an
    end within the radius of the box, or the segment within the radius of a box corner (a diagnostic
    model: the boundary it gives is not the exact one)."""
    e = es.edges_m
    x0, x1, y0, y1 = float(px.min()), float(px.max()), float(py.min()), float(py.max())

    def to_box(x: Any, y: Any) -> Any:
        return np.hypot(np.maximum(0.0, np.maximum(x0 - x, x - x1)), np.maximum(0.0, np.maximum(y0 - y, y - y1)))

    d = np.minimum(to_box(e[:, 0], e[:, 1]), to_box(e[:, 3], e[:, 4]))
    ax, ay, ex, ey = e[:, 0], e[:, 1], e[:, 3] - e[:, 0], e[:, 4] - e[:, 1]
    ee = np.maximum(ex * ex + ey * ey, 1e-300)
    for cx, cy in ((x0, y0), (x0, y1), (x1, y0), (x1, y1)):
        t = np.clip(((cx - ax) * ex + (cy - ay) * ey) / ee, 0.0, 1.0)
        d = np.minimum(d, np.hypot(ax + t * ex - cx, ay + t * ey - cy))
    return es.subset(np.flatnonzero(d <= radius_m))


def profile_model(model: Any, n_tiles: int, level: int = 19, far: bool = False,
                  near_m: tuple[float, ...] = (), **skymask_kw: Any) -> dict[str, float]:
    """Stage times [µs per outdoor point] and kernel counters [per point] over ``n_tiles`` sampled tiles.

    The kernel runs twice on every tile, in the same run: ``kernel0`` with the warm start and the tile
    cull off (the grid culls only: the kernel before this branch) and ``kernel`` as the build runs it;
    both must give the same winners. ``encode`` is zstd at the build's level, ``encode19`` at ``level``.
    ``open_bins``: the share of bins with open sky (per point, ×360 bins); with ``far``, also the share of
    bins won by an edge beyond 200 m (``far_bins``) and the distinct winners within 200 m (``near_winners``).
    ``near_m``: also time the kernel on the edges within each of these radii of the tile only
    (``kernel_near<R>``; :func:`near_edges`), which tells how much of its time the far model costs.
    """
    from shadowmatch.core.tiles.tileformat import TileBoundaries, encode_tile
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, plan_tiles, tile_edges, tile_points
    from shadowmatch.worker.skymask import CULL_MIN_EDGES, skymask

    fps = Footprints(model)
    scheme, tiles = plan_tiles(model, 1.0, footprints=fps)
    ecef = edges_to_ecef(model_edges(model), model.origin_lat_deg, model.origin_lon_deg)
    clock = time.process_time
    tot: dict[str, float] = {}
    n_out = 0
    n_bytes = n_bytes19 = 0
    for t in sample_tiles(tiles, n_tiles):
        c0 = clock()
        tp = tile_points(model, scheme, t, footprints=fps)
        c1 = clock()
        o = tp.outdoor
        if not o.any():
            continue
        es = tile_edges(ecef, scheme, t, tp.east_m[o], tp.north_m[o], tp.z_m[o])
        c2 = clock()
        args = (tp.east_m[o], tp.north_m[o], tp.z_m[o], es, 360)
        base = skymask(*args, values=False, warm=False, tile_cull=False, far_field=False, **skymask_kw)
        c3 = clock()
        res = skymask(*args, values=False, tile_cull=False, **skymask_kw)
        c4 = clock()
        if not np.array_equal(base.bin_edge, res.bin_edge):
            raise SystemExit(f"tile {t}: the shortcuts changed the winners")
        tb = TileBoundaries(tile=t, points_per_side=scheme.points_per_side, n_az=360, height_above_ground_m=1.5,
                            outdoor=o, ground_h_m=tp.ground_h_m[o], edges_m=es.edges_m, run_counts=res.run_counts,
                            run_lengths=res.run_lengths, run_edges=res.run_edges)
        c5 = clock()
        payload = encode_tile(tb, level=BUILD_ZSTD_LEVEL)
        c6 = clock()
        n_bytes19 += len(encode_tile(tb, level=level))
        c7 = clock()
        n = int(o.sum())
        n_out += n
        n_bytes += len(payload)
        for key, v in (("points", c1 - c0), ("edges", c2 - c1), ("kernel0", c3 - c2), ("kernel", c4 - c3),
                       ("runs", c5 - c4), ("encode", c6 - c5), ("encode19", c7 - c6)):
            tot[key] = tot.get(key, 0.0) + v
        for key, v in res.stats.items():
            tot[key] = tot.get(key, 0.0) + v
        tot["edges_tested0"] = tot.get("edges_tested0", 0.0) + base.stats["edges_tested"]
        for r_m in near_m:
            sub = near_edges(es, args[0], args[1], r_m)
            c8 = clock()
            # the culls as on the whole model (the default would turn them off on a small near model)
            kw = dict(skymask_kw, cull=True) if len(es) > CULL_MIN_EDGES and "cull" not in skymask_kw else skymask_kw
            skymask(args[0], args[1], args[2], sub, 360, values=False, **kw)
            key = f"kernel_near{r_m:g}"
            tot[key] = tot.get(key, 0.0) + (clock() - c8)
        be = res.bin_edge
        s = np.sort(be, axis=1)
        distinct = (s[:, 1:] != s[:, :-1]).sum(axis=1) + 1 - (s[:, 0] < 0)
        tot["winners"] = tot.get("winners", 0.0) + float(distinct.sum())
        tot["runs_n"] = tot.get("runs_n", 0.0) + float(len(tb.run_lengths))
        tot["open_bins"] = tot.get("open_bins", 0.0) + float(tb.run_lengths[tb.run_edges < 0].sum()) / 360.0
        if far:  # where the winners are: bins won beyond 200 m, distinct winners within 200 m
            dist = skymask(*args, bins=False, **skymask_kw).dist_m
            tot["far_bins"] = tot.get("far_bins", 0.0) + float((dist > 200.0).sum() - np.isinf(dist).sum()) / 360.0
            near = np.where(dist <= 200.0, be, -1)
            s = np.sort(near, axis=1)
            tot["near_winners"] = tot.get("near_winners", 0.0) + float(
                ((s[:, 1:] != s[:, :-1]) & (s[:, 1:] >= 0)).sum() + (s[:, 0] >= 0).sum())
    timed = ("points", "edges", "kernel0", "kernel", "runs", "encode", "encode19")
    out = {k: (v * 1e6 if k in timed or k.startswith("kernel_near") else v) / n_out for k, v in tot.items()}
    out["outdoor"] = n_out
    out["B_per_boundary"] = n_bytes / n_out
    out["B_per_boundary19"] = n_bytes19 / n_out
    out["edges_total"] = len(ecef)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="tst,syn400,syn1265,dense")
    ap.add_argument("--tiles", type=int, default=12)
    ap.add_argument("--level", type=int, default=19)
    ap.add_argument("--far", action="store_true",
                    help="also where the winners are (bins won beyond 200 m, winners within 200 m; one more kernel run)")
    ap.add_argument("--near", default="",
                    help="comma-separated radii [m]: also time the kernel on the edges within each radius of the tile "
                         "only (how much of its time the far model costs; not the exact boundary)")
    args = ap.parse_args()
    print(f"build_profile: {args.tiles} sampled tiles per model, one core, CPU time; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    # compile / load the kernel first
    from shadowmatch.worker.build import _warm_up

    _warm_up()
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL

    stages = ("points", "edges", "kernel", "runs", "encode")
    print(f"{'model':9s} {'edges':>6s} {'outdoor':>8s} " + " ".join(f"{s:>7s}" for s in stages)
          + f" {'total':>7s}  µs/pt (encode: zstd-{BUILD_ZSTD_LEVEL}) | same run, before: kernel without warm "
          f"start and tile cull, zstd-{args.level}, total | per point: cells, tested (before), projected, "
          f"binned, won; runs; B/boundary (zstd-{args.level}); open-sky bins")
    near_m = tuple(float(v) for v in args.near.split(",") if v.strip())
    totals: dict[str, tuple[float, float]] = {}
    near_k: dict[str, dict[float, float]] = {}
    for name in args.models.split(","):
        model = load(name)
        if model is None:
            print(f"{name}: data not found, skipped")
            continue
        r = profile_model(model, args.tiles, args.level, far=args.far, near_m=near_m)
        total = sum(r[s] for s in stages)
        before = r["points"] + r["edges"] + r["kernel0"] + r["runs"] + r["encode19"]
        totals[name] = (total, before)
        print(f"{name:9s} {r['edges_total']:6d} {r['outdoor']:8.0f} " + " ".join(f"{r[s]:7.1f}" for s in stages)
              + f" {total:7.1f}        | {r['kernel0']:7.1f} {r['encode19']:7.1f} {before:7.1f} | "
              f"{r['cells_checked']:.0f}, {r['edges_tested']:.0f} ({r['edges_tested0']:.0f}), "
              f"{r['edges_projected']:.0f}, {r['edges_binned']:.0f}, {r['winners']:.1f}; {r['runs_n']:.1f}; "
              f"{r['B_per_boundary']:.1f} ({r['B_per_boundary19']:.1f}); open sky {100 * r['open_bins']:.1f} % of bins; "
              f"far {r.get('far_cells_checked', 0):.0f}, {r.get('far_cells_opened', 0):.0f}"
              + (f"; won beyond 200 m {100 * r['far_bins']:.1f} % of bins, winners within 200 m {r['near_winners']:.1f}"
                 if args.far else ""), flush=True)
        near_k[name] = {r_m: r[f"kernel_near{r_m:g}"] for r_m in near_m}
        near_k[name][math.inf] = r["kernel"]
        if near_m:
            print(f"{'':9s} kernel on the edges within R of the tile only (µs/pt; share of the whole kernel): "
                  + ", ".join(f"R {r_m:g} m {v:.1f} ({100 * v / r['kernel']:.0f} %)" for r_m, v in near_k[name].items()
                              if r_m < math.inf), flush=True)
    for a, b, target in (("syn1265", "syn400", 1.2), ("dense", "tst", 1.5)):
        if a in totals and b in totals:
            print(f"CPU per outdoor point {a} / {b}: {totals[a][0] / totals[b][0]:.2f} now, "
                  f"{totals[a][1] / totals[b][1]:.2f} before (target ≤ {target})")
            if near_m:
                print(f"  kernel alone {a} / {b}: " + ", ".join(
                    f"{near_k[a][r_m] / near_k[b][r_m]:.2f} with the edges within {r_m:g} m" for r_m in near_m)
                      + f", {near_k[a][math.inf] / near_k[b][math.inf]:.2f} with all edges")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
