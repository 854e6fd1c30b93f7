"""Tile size and codec speed: bytes per outdoor boundary, encode/decode boundaries/s, alternatives.

Usage: python benchmarks/tile_size.py [--source canyon|tst|synthetic|dense|delft|zurich|shinjuku] [--tiles K]
       python benchmarks/tile_size.py --archive PATH.pmtiles [--tiles K]

Sources:
  canyon     a generated street canyon (brute-force kernel; needs nothing else)
  synthetic  the worker's synthetic city (needs shadowmatch[worker])
  tst        the worker's build of ../shared/data/hk_tst/model/demo_HK_TST_fix.kml (or $SHADOWMATCH_DATA)
  delft, zurich, shinjuku   K tiles spread over the real model, computed as the build does (Shinjuku: the
             nine PLATEAU LoD2 vector tiles)

Prints, for the same boundaries encoded several ways, bytes per outdoor boundary and the ratio to
the 360 bytes of a raw 1°-resolution uint8 boundary, then encode and decode speed of format v1
(one core), decode both with and without the distances. Targets: ≤ 18 B per outdoor boundary
including edge distances (issue 22: ≤ 20 B on every real model, goal 14); decode ≥ 300,000 boundaries/s
(elevations, one core). ``--v2-candidates`` also prints the sizes of three neighbour-predicted codings of the runs
(measured, not adopted: docs/tile-format.md §6). Then the same tiles with their runs merged as the build merges
them by default (worker/runmerge.py) against the exact runs: runs and bytes per boundary, decode speed, the largest
and 99th-percentile elevation and distance errors over all bins, and the merging's CPU per point (against the
kernel's on the sampled sources). Last, format 2 (run ends predicted from the edges, docs/tile-format.md §7)
against format 1 on the exact runs and merged as a build merges them: bytes, run ends predicted, decode speed; and
format 3 (each boundary from the point north of it, §9) against format 2 on the exact runs.

``--archive`` instead reads an archive that a build wrote (either format) and prints where its bytes go: each body
section's raw and compressed bytes per outdoor boundary (each section compressed alone at the build's level, an
estimate of its share: the tile compresses its body as one frame), for the whole archive and for its K largest
tiles, with their runs and edges.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import zstandard

from shadowmatch.core.tiles.edges import brute_force_bin_edges, runs_from_bin_edges
from shadowmatch.core.tiles.tileformat import TileBoundaries, decode_tile, encode_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme
from shadowmatch.tools.datapaths import shared_data_dir

REPO = Path(__file__).resolve().parents[1]
DATA = shared_data_dir(Path(__file__).resolve().parents[1])


def canyon_tiles(n_side: int = 48, seed: int = 0) -> list[TileBoundaries]:
    """Two tiles of a generated city block grid: canyons 12-24 m wide, blocks of 3-8 buildings 15-90 m."""
    rng = np.random.default_rng(seed)
    scheme = TileScheme(20, n_side)  # ~0.73 m spacing at 22° N
    out = []
    for tile in (TileId(20, 856850, 457622), TileId(20, 856851, 457622)):
        e, n = scheme.point_enu(tile)
        edges = []
        polys = []
        x = -120.0
        while x < 120:
            w = rng.uniform(20, 45)
            y = -120.0
            while y < 120:
                d = rng.uniform(20, 45)
                # split each block into buildings along x
                xs = np.sort(np.concatenate(([x, x + w], rng.uniform(x, x + w, rng.integers(1, 3)))))
                for a, b in itertools.pairwise(xs):
                    h = float(rng.uniform(15, 90))
                    ring = [(a, y), (b, y), (b, y + d), (a, y + d)]
                    polys.append((a, y, b, y + d))
                    for p, q in zip(ring, ring[1:] + ring[:1], strict=True):
                        edges.append([p[0], p[1], h, q[0], q[1], h])
                y += d + rng.uniform(12, 24)
            x += w + rng.uniform(12, 24)
        edges_m = np.array(edges)
        inside = np.zeros(len(e), dtype=bool)
        for a, y0, b, y1 in polys:
            inside |= (e > a) & (e < b) & (n > y0) & (n < y1)
        outdoor = ~inside
        idx = np.flatnonzero(outdoor)
        ground = np.zeros(len(idx))
        # cull edges far away to keep the brute force affordable
        cx, cy = (edges_m[:, 0] + edges_m[:, 3]) / 2, (edges_m[:, 1] + edges_m[:, 4]) / 2
        near = np.hypot(cx, cy) < 160
        be, _, _ = brute_force_bin_edges(e[idx], n[idx], ground + 1.5, edges_m[near], 360, chunk=16)
        out.append(TileBoundaries.from_bin_edges(tile, n_side, 1.5, outdoor, ground, edges_m[near], be))
    return out


def worker_tiles(model_paths: list[Path] | None, max_tiles: int) -> list[TileBoundaries]:
    """Build an archive with the worker and read its tiles back as TileBoundaries."""
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.worker.build import build_archive  # type: ignore[import-not-found]

    if model_paths is None:
        from shadowmatch.worker.synthetic import synthetic_city  # type: ignore[import-not-found]

        city = synthetic_city()
        model = getattr(city, "model", city[0] if isinstance(city, tuple) else city)
    else:
        from shadowmatch.worker.loaders import load_model  # type: ignore[import-not-found]

        model = load_model(model_paths)
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "bench.pmtiles"
        build_archive(model, out, progress=False, workers=2, run_tolerance_deg=0.0)  # exact: merged below
        with ArchiveReader(out) as r:
            full = sorted(((decode_tile(p).boundaries.n_outdoor, t) for t, p in r.iter_payloads()), key=lambda x: -x[0])
    # the fullest tiles computed again by the kernel: their edges unquantised, as the build has them before it
    # encodes (a decoded tile's edges are quantised, so the quantisation's own error would not show)
    return kernel_tiles(model, [t for _, t in full[:max_tiles]])


def sampled_tiles(model, k: int) -> list[TileBoundaries]:
    """``k`` tiles spread over the model's build order, computed directly with the kernel (no archive)."""
    from shadowmatch.worker.grid import Footprints, plan_tiles  # type: ignore[import-not-found]

    fps = Footprints(model)
    _, tiles = plan_tiles(model, 1.0, footprints=fps)
    return kernel_tiles(model, [tiles[i] for i in np.unique(np.linspace(0, len(tiles) - 1, k).round().astype(int))],
                        fps)


def kernel_tiles(model, pick: list, fps=None) -> list[TileBoundaries]:
    """The tiles ``pick`` computed directly with the kernel (no archive), as the build computes them, with the
    kernel's exact runs and unquantised edges; their kernel CPU is added to :data:`KERNEL_CPU_S`."""
    from shadowmatch.worker.edgesets import model_edges  # type: ignore[import-not-found]
    from shadowmatch.worker.grid import (  # type: ignore[import-not-found]
        Footprints,
        edges_to_ecef,
        plan_tiles,
        tile_edges,
        tile_points,
    )
    from shadowmatch.worker.skymask import skymask  # type: ignore[import-not-found]

    fps = Footprints(model) if fps is None else fps
    scheme, _ = plan_tiles(model, 1.0, footprints=fps)
    ecef = edges_to_ecef(model_edges(model), model.origin_lat_deg, model.origin_lon_deg)
    skymask(np.zeros(1), np.zeros(1), np.zeros(1), tile_edges(ecef, scheme, pick[0], np.zeros(1), np.zeros(1),
                                                              np.zeros(1)), 360, values=False, bins=False)  # compile
    out = []
    for t in pick:
        tp = tile_points(model, scheme, t, footprints=fps)
        o = tp.outdoor
        if not o.any():
            continue
        px, py, pz = tp.east_m[o], tp.north_m[o], tp.z_m[o]
        c0 = time.process_time()
        es = tile_edges(ecef, scheme, t, px, py, pz)  # as the build computes a tile
        r = skymask(px, py, pz, es, 360, values=False, bins=False, tile_cull=False)
        KERNEL_CPU_S[0] += time.process_time() - c0
        out.append(TileBoundaries(tile=t, points_per_side=scheme.points_per_side, n_az=360,
                                  height_above_ground_m=1.5, outdoor=o, ground_h_m=tp.ground_h_m[o],
                                  edges_m=es.edges_m, run_counts=r.run_counts,
                                  run_lengths=r.run_lengths, run_edges=r.run_edges))
    return out


KERNEL_CPU_S = [0.0]
"""CPU seconds of the kernel (tile edges and skymask) in :func:`sampled_tiles`: the build's cost per point to
compare the run merging with."""


def merge_tile(tb: TileBoundaries) -> tuple[TileBoundaries, float]:
    """The tile's runs merged as the build merges them (worker/runmerge.py, the default tolerances), and the CPU
    seconds that took. The points are where the decoder puts them; ``tb`` holds the exact runs."""
    from dataclasses import replace

    from shadowmatch.worker.build import BuildParams, merge_tile_runs  # type: ignore[import-not-found]
    from shadowmatch.worker.runmerge import DEFAULT_TOL_EL_DEG  # type: ignore[import-not-found]

    _, _, east, north = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
    idx = tb.point_index()
    t = time.process_time()
    c, ln, e = merge_tile_runs(east[idx], north[idx], tb.ground_h_m + tb.height_above_ground_m, tb.ground_h_m,
                               tb.edges_m, tb.run_counts, tb.run_lengths, tb.run_edges,
                               BuildParams(run_tolerance_deg=DEFAULT_TOL_EL_DEG, tile_format=1), quantum_m=tb.quantum_m)
    return replace(tb, run_counts=c, run_lengths=ln, run_edges=e), time.process_time() - t


def written_tile(tb: TileBoundaries, tile_format: int = 1):
    """The tile as a build of ``tile_format`` with merged runs (``--run-tolerance-deg 0.2``, format 1's default; format
    2's default build writes the exact runs) writes it from the exact runs ``tb``: merged or exact
    (``MERGE_MIN_GAIN``), the bins that would decode beyond the tolerance repaired (worker/build.py ``tile_runs``),
    for format 2 the run ends moved to their predictions where the tolerance allows (``snap_tile_runs``); and the
    RepairStats."""
    from dataclasses import replace

    from shadowmatch.worker.build import BuildParams, snap_tile_runs, tile_runs  # type: ignore[import-not-found]
    from shadowmatch.worker.runmerge import DEFAULT_TOL_EL_DEG  # type: ignore[import-not-found]

    _, _, east, north = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
    idx = tb.point_index()
    params = BuildParams(tile_format=tile_format, run_tolerance_deg=DEFAULT_TOL_EL_DEG)
    px, py, pz = east[idx], north[idx], tb.ground_h_m + tb.height_above_ground_m
    c, ln, e, edges, st = tile_runs(px, py, pz, tb.ground_h_m, tb.edges_m, tb.run_counts, tb.run_lengths, tb.run_edges,
                                    params, quantum_m=tb.quantum_m)
    w = replace(tb, run_counts=c, run_lengths=ln, run_edges=e, edges_m=edges)
    return snap_tile_runs(w, px, py, pz, tb.run_counts, tb.run_lengths, tb.run_edges, params), st


def exact_values(tb: TileBoundaries) -> tuple[np.ndarray, np.ndarray]:
    """The exact boundary of a tile of exact runs: float64, unquantised edges, elevation [deg] and distance [m]."""
    from shadowmatch.core.tiles.edges import runs_values

    _, _, east, north = TileScheme(tb.tile.z, tb.points_per_side).point_positions(tb.tile)
    idx = tb.point_index()
    pz = tb.ground_h_m + tb.height_above_ground_m
    return runs_values(east[idx], north[idx], pz, tb.edges_m, tb.run_counts, tb.run_lengths, tb.run_edges, tb.n_az)


def merge_report(tbs: list[TileBoundaries], n_out: int, rate) -> None:
    """Exact against merged runs (the build's default): runs, bytes, decode speed, the errors against the exact
    boundary over every bin, and the merging's CPU per point against the kernel's."""
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL  # type: ignore[import-not-found]

    merged, cpu = [], 0.0
    merge_tile(tbs[0])  # compile
    for tb in tbs:
        m, dt = merge_tile(tb)
        merged.append(m)
        cpu += dt
    written, reps = [], None
    for tb in tbs:
        w, st = written_tile(tb)
        written.append(w)
        reps = st if reps is None else reps + st
    err: dict[str, list[np.ndarray]] = {k: [] for k in ("el_x", "el_m", "el_c", "dr_x", "dr_m", "dr_c", "da_m",
                                                         "el_w", "dr_w")}
    sky_flips = {"x": 0, "m": 0, "c": 0, "w": 0}
    miss_w = [0, 0]
    for tb, m, w in zip(tbs, merged, written, strict=True):
        el_x, d_x = exact_values(tb)
        fin = np.isfinite(d_x)
        changed = np.repeat(tb.run_edges, tb.run_lengths) != np.repeat(m.run_edges, m.run_lengths)
        changed = changed.reshape(el_x.shape)
        for key, t in (("x", tb), ("m", m), ("w", w)):
            dec = decode_tile(encode_tile(t, level=1))
            flip = fin != np.isfinite(dec.dist_m)  # a finite distance decoded as +inf or the reverse
            sky_flips[key] += int(flip.sum())
            if key == "m":
                sky_flips["c"] += int((flip & changed).sum())
            e = np.abs(dec.el_deg.astype(np.float64) - el_x)
            dd = np.abs(np.where(fin, dec.dist_m, 0.0).astype(np.float64) - np.where(fin, d_x, 0.0))
            rel = dd / np.where(fin, d_x, 1.0)
            err[f"el_{key}"].append(e.ravel())
            if key == "w":  # the repairs' distance bound: max(2 %, 5 mm), and +inf exactly where the exact is
                miss_w[0] += int((flip | (fin & (dd > np.maximum(0.02 * np.where(fin, d_x, 0.0), 0.005) + 1e-5))).sum())
                miss_w[1] += int((e > 0.2 + 1e-4).sum())
            err[f"dr_{key}"].append(rel[fin])
            if key == "m":
                err["el_c"].append(e[changed])
                err["dr_c"].append(rel[changed & fin])
                err["da_m"].append(dd[fin])
    ee = {k: np.concatenate(v) for k, v in err.items()}

    def mx(k: str) -> float:
        return float(ee[k].max(initial=0.0))
    sizes = {}
    for name, ts in (("exact", tbs), ("merged", merged)):
        p19 = [encode_tile(t) for t in ts]
        sizes[name] = (sum(len(p) for p in p19) / n_out,
                       sum(len(encode_tile(t, level=BUILD_ZSTD_LEVEL)) for t in ts) / n_out,
                       sum(len(t.run_lengths) for t in ts) / n_out,
                       float(np.mean([len(np.unique(t.run_edges)) for t in ts])),
                       rate(lambda p19=p19: [decode_tile(p).el_deg for p in p19]))
    print("\nrun merging (worker/runmerge.py; the build's default, 0.2° / 2 %) against the exact runs, same tiles:")
    print(f"{'runs':8s} {'runs/boundary':>13s} {'edges/tile':>10s} {'B/b zstd-19':>11s} "
          f"{f'B/b zstd-{BUILD_ZSTD_LEVEL}':>10s} {'decode el/s':>12s}")
    for name, (b19, b9, runs, edges, dec) in sizes.items():
        print(f"{name:8s} {runs:13.1f} {edges:10.0f} {b19:11.2f} {b9:10.2f} {dec:12,.0f}")
    print(f"merged / exact: runs {sizes['merged'][2] / sizes['exact'][2]:.2f}×, bytes (zstd-{BUILD_ZSTD_LEVEL}) "
          f"{sizes['merged'][1] / sizes['exact'][1]:.2f}×, decode {sizes['merged'][4] / sizes['exact'][4]:.2f}×")
    from shadowmatch.worker.build import MERGE_MIN_GAIN  # type: ignore[import-not-found]

    chosen = 0
    for tb, m in zip(tbs, merged, strict=True):  # as compute_tile chooses, before the repairs
        keep = len(m.run_lengths) <= MERGE_MIN_GAIN * len(tb.run_lengths)
        chosen += len(encode_tile(m if keep else tb, level=BUILD_ZSTD_LEVEL))
    w_bytes = sum(len(encode_tile(w, level=BUILD_ZSTD_LEVEL)) for w in written)
    print(f"as the build writes them (merged, or exact where merging removed under {1 - MERGE_MIN_GAIN:.0%} of the runs; "
          f"then the repairs): {chosen / n_out:.2f} B/boundary at zstd-{BUILD_ZSTD_LEVEL} before the repairs, "
          f"{w_bytes / n_out:.2f} after ({w_bytes / chosen:.3f}×; {w_bytes / n_out / sizes['exact'][1]:.2f}× exact)")
    assert reps is not None
    print(f"repairs (bins on their exact edge decoded beyond 0.2° or max(2 %, 5 mm)): {reps.checked:,} bins checked, "
          f"{reps.missed:,} missed ({reps.missed / n_out:.3f} per boundary), {reps.repaired:,} repaired, "
          f"{reps.unrepairable:,} not repairable, {reps.no_room:,} without room in the edge table")
    n_bins = len(ee["el_m"])
    print(f"errors of the decoded tiles against the exact boundary (float64, unquantised edges), over all {n_bins:,} "
          f"bins, max / p99:\n"
          f"  exact runs (the quantisation alone): elevation {mx('el_x'):.4f}° / {np.percentile(ee['el_x'], 99):.4f}°, "
          f"distance {100 * mx('dr_x'):.2f} % / {100 * np.percentile(ee['dr_x'], 99):.3f} %\n"
          f"  merged runs:                         elevation {mx('el_m'):.4f}° / {np.percentile(ee['el_m'], 99):.4f}°, "
          f"distance {100 * mx('dr_m'):.2f} % / {100 * np.percentile(ee['dr_m'], 99):.3f} % "
          f"({mx('da_m'):.2f} m / {np.percentile(ee['da_m'], 99):.3f} m)\n"
          f"  as written (with the repairs):       elevation {mx('el_w'):.4f}° / {np.percentile(ee['el_w'], 99):.4f}°, "
          f"distance {100 * mx('dr_w'):.2f} % / {100 * np.percentile(ee['dr_w'], 99):.3f} %; bins beyond 0.2° "
          f"{miss_w[1]}, beyond max(2 %, 5 mm) or +inf in one only {miss_w[0]}\n"
          f"  the {len(ee['el_c']):,} bins whose edge the merging changed ({100 * len(ee['el_c']) / n_bins:.1f} %): "
          f"elevation max {mx('el_c'):.4f}° (tolerance 0.2°), distance max {100 * mx('dr_c'):.2f} % (tolerance 2 %)\n"
          f"  bins whose distance is finite in one and +inf in the other: exact runs {sky_flips['x']}, merged "
          f"{sky_flips['m']}, of them in changed bins {sky_flips['c']}; as written {sky_flips['w']}")
    line = f"merging CPU {cpu / n_out * 1e6:.2f} µs per outdoor point"
    if KERNEL_CPU_S[0] > 0:
        k = KERNEL_CPU_S[0] / n_out * 1e6
        line += f"; the kernel {k:.1f} µs on the same points: build CPU per point × {(k + cpu / n_out * 1e6) / k:.3f}"
    print(line)


REAL = {"delft": "cityjson/delft.json", "zurich": "cityjson/zurich_subset_lod2.json",
        "shinjuku": "tokyo_plateau/shinjuku_lod2_mvt"}
"""The real models besides TST (``--source``), as paths under the shared data folder."""


def dense_district():
    """The dense stand-in for a real LoD1 district (benchmarks/build_profile.py): the synthetic city at
    1.2 km with 10-20 m canyons and 60 m blocks."""
    from shadowmatch.worker.synthetic import synthetic_city  # type: ignore[import-not-found]

    return synthetic_city(seed=0, size_m=1200.0, block_m=60.0, street_width_m=(10.0, 20.0)).model


def per_azimuth_sizes(decoded: list) -> dict[str, int]:
    """Sizes of the per-azimuth alternatives, over all tiles."""
    cctx = zstandard.ZstdCompressor(level=19)
    raw = el_only = el_dist = el_nodelta = 0
    for d in decoded:
        el = d.el_deg
        q = np.clip(np.rint(el * 2), 0, 180).astype(np.uint8)  # 0.5° steps: error ≤ 0.25°
        raw += el.shape[0] * 360
        dq = np.diff(q.astype(np.int16), axis=1, prepend=0).astype(np.uint8)
        el_only += len(cctx.compress(dq.tobytes()))
        el_nodelta += len(cctx.compress(q.tobytes()))
        dist = np.where(np.isfinite(d.dist_m), np.clip(np.rint(d.dist_m * 10), 0, 65534), 65535).astype(np.uint16)
        dd = np.diff(dist.astype(np.int32), axis=1, prepend=0).astype(np.uint16)
        planes = dd.view(np.uint8).reshape(-1, 2).T.tobytes()
        el_dist += len(cctx.compress(dq.tobytes() + planes))
    return {"raw": raw, "el_zstd": el_nodelta, "el_delta_zstd": el_only, "el_dist_delta_zstd": el_dist}


def neighbour_prediction_sizes(tbs: list[TileBoundaries], level: int) -> dict[str, int]:
    """Bytes of the run streams (counts, lengths, edge ids: planes of 2-byte values, one zstd frame per tile)
    coded four ways: as v1 does, and predicted from a neighbouring point (the point above, else none):
    ``copy``: the bins whose edge is the neighbour's marked as copies, the rest as runs; ``starts``: each run's
    start as its offset from the start of the same edge's run at the neighbour (lengths where it has none);
    ``offsets``: each run's edge as the offset of the same edge in the neighbour's run list."""
    from shadowmatch.core.tiles.tileformat import _planes

    cctx = zstandard.ZstdCompressor(level=level)

    def zz(v: np.ndarray) -> np.ndarray:
        return ((v << 1) ^ (v >> 63)).astype(np.uint64)

    def u16(v: np.ndarray) -> bytes:
        return _planes(np.asarray(v).astype(np.uint64), 2)

    out = {"v1": 0, "copy": 0, "starts": 0, "offsets": 0}
    for tb in tbs:
        n_side, n = tb.points_per_side, tb.n_outdoor
        c, length, e = tb.run_counts, tb.run_lengths, tb.run_edges
        idx = tb.point_index()
        pos = np.full(n_side * n_side, -1)
        pos[idx] = np.arange(n)
        ref = np.where(idx >= n_side, pos[np.maximum(idx - n_side, 0)], -1)
        out["v1"] += len(cctx.compress(u16(c) + u16(length) + u16(e + 1)))
        bins = np.repeat(e, length).reshape(n, tb.n_az)
        m = bins.copy()
        has = ref >= 0
        same = np.zeros_like(bins, dtype=bool)
        same[has] = bins[has] == bins[ref[has]]
        m[same] = -2
        c2, l2, e2 = runs_from_bin_edges(m)
        out["copy"] += len(cctx.compress(u16(c2) + u16(l2) + u16(e2 + 2)))
        first = np.concatenate(([0], np.cumsum(c)[:-1]))
        pt = np.repeat(np.arange(n), c)
        starts = np.cumsum(length) - length - np.repeat(np.cumsum(length)[first] - length[first], c)
        key = pt.astype(np.int64) * 65536 + (e + 1)
        order = np.argsort(key, kind="stable")
        q = ref[pt].astype(np.int64) * 65536 + (e + 1)
        i = np.minimum(np.searchsorted(key[order], q), len(key) - 1)
        found = (ref[pt] >= 0) & (key[order][i] == q)
        res = np.where(found, starts - starts[order[i]], 0)
        flags = np.packbits(found).tobytes()
        out["starts"] += len(cctx.compress(u16(c) + u16(e + 1) + u16(zz(res[found])) + u16(length[~found]) + flags))
        j_own = np.arange(len(e)) - first[pt]
        j_ref = np.where(found, order[i] - first[np.maximum(ref[pt], 0)], 0)
        out["offsets"] += len(cctx.compress(u16(c) + u16(length) + u16(zz(np.where(found, j_ref - j_own, 0)))
                                            + flags + u16(e[~found] + 1)))
    return out


SOURCES = ("canyon", "synthetic", "tst", "dense", "delft", "zurich", "shinjuku")
"""The tile sources of ``--source`` (this benchmark and ``decode_js.py``)."""


def tiles_for_source(source: str, max_tiles: int) -> list[TileBoundaries] | None:
    """The tiles of one ``--source``; None (and a message) when its data is absent."""
    if source == "canyon":
        return canyon_tiles()
    if source == "synthetic":
        return worker_tiles(None, max_tiles)
    if source == "dense":
        return sampled_tiles(dense_district(), max_tiles)
    if source in REAL:
        p = DATA / REAL[source]
        if not p.exists():
            print(f"skip: {p} not found (set SHADOWMATCH_DATA)")
            return None
        from shadowmatch.worker.loaders import load_model  # type: ignore[import-not-found]

        return sampled_tiles(load_model(p), max_tiles)
    kml = DATA / "hk_tst" / "model" / "demo_HK_TST_fix.kml"
    if not kml.exists():
        print(f"skip: {kml} not found (set SHADOWMATCH_DATA)")
        return None
    return worker_tiles([kml], max_tiles)


def _decode_in_turns(rate, a: list[bytes], b: list[bytes], rounds: int = 2) -> tuple[list[float], list[float]]:
    """Elevations of payloads ``a`` and of ``b`` decoded in turns, ``rounds`` times: each one's rates (``rate``)."""
    ra: list[float] = []
    rb: list[float] = []
    for _ in range(rounds):
        ra.append(rate(lambda: [decode_tile(p).el_deg for p in a]))
        rb.append(rate(lambda: [decode_tile(p).el_deg for p in b]))
    return ra, rb


def format_2_report(tbs: list[TileBoundaries], n_out: int, rate, level: int) -> None:
    """Format 2 (run ends predicted from the edges, docs/tile-format.md §7) against format 1 on the same tiles, the
    exact runs and as the build writes them: bytes per boundary, the share of run ends predicted, decode speed
    (elevations, one core) of both formats in turns."""
    from shadowmatch.core.tiles import runpredict
    from shadowmatch.core.tiles.tileformat import _read_boundaries

    written = {f: [written_tile(tb, f)[0] for tb in tbs] for f in (1, 2)}
    print(f"\nformat 2 against format 1 (zstd-{level}, the build's level):")
    for name, g1, g2 in (("exact runs", tbs, tbs), ("merged, as built", written[1], written[2])):
        p1 = [encode_tile(t, level=level) for t in g1]
        p2 = [encode_tile(t, level=level, version=2) for t in g2]
        zero = total = 0
        for p in p2:
            d = _read_boundaries(p)
            eq, px, py, pz = runpredict.tile_inputs(d)
            res = runpredict.residuals(eq, px, py, pz, d.run_counts, d.run_lengths, d.run_edges, d.n_az)
            zero += int((res == 0).sum())
            total += len(res)
        r1, r2 = _decode_in_turns(rate, p1, p2)
        b1, b2 = sum(map(len, p1)) / n_out, sum(map(len, p2)) / n_out
        print(f"  {name:20s} {b1:6.2f} -> {b2:6.2f} B/boundary ({b2 / b1:.2f}×), {100 * zero / max(total, 1):.2f} % of "
              f"run ends predicted; decode, elevations: format 1 " + " / ".join(f"{v:,.0f}" for v in r1)
              + " /s, format 2 " + " / ".join(f"{v:,.0f}" for v in r2) + " /s ("
              + " / ".join(f"{b / a:.2f}×" for a, b in zip(r1, r2, strict=True)) + ")")
    # format 3 (each boundary from the point north of it, docs/tile-format.md §9) of the exact runs, against format 2
    p2 = [encode_tile(t, level=level, version=2) for t in tbs]
    p3 = [encode_tile(t, level=level, version=3) for t in tbs]
    r2, r3 = _decode_in_turns(rate, p2, p3)
    b2, b3 = sum(map(len, p2)) / n_out, sum(map(len, p3)) / n_out
    print(f"  {'format 3, exact runs':20s} {b2:6.2f} -> {b3:6.2f} B/boundary ({b3 / b2:.2f}× format 2's); decode, "
          f"elevations: format 2 " + " / ".join(f"{v:,.0f}" for v in r2) + " /s, format 3 "
          + " / ".join(f"{v:,.0f}" for v in r3) + " /s (" + " / ".join(f"{b / a:.2f}×" for a, b in zip(r2, r3, strict=True))
          + ")")


def archive_sections(path: Path, k: int) -> int:
    """Where the bytes of the archive at ``path`` go, section by section (module docstring, ``--archive``)."""
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.tileformat import SECTION_NAMES, read_header, section_sizes
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL  # type: ignore[import-not-found]

    total = {name: [0, 0] for name in SECTION_NAMES}
    rows = []
    n_out = n_bytes = n_runs = 0
    versions = set()
    with ArchiveReader(path) as r:
        for tile, payload in r.iter_payloads():
            h = read_header(payload)
            if h.n_outdoor == 0:
                continue
            versions.add(h.version)
            sizes = section_sizes(decode_tile(payload).boundaries, level=BUILD_ZSTD_LEVEL, version=h.version)
            for name, (raw, packed) in sizes.items():
                total[name][0] += raw
                total[name][1] += packed
            n_out += h.n_outdoor
            n_bytes += len(payload)
            n_runs += h.n_runs
            rows.append((len(payload), tile, h, sizes))
    if not n_out:
        print(f"{path}: no tile with an outdoor point")
        return 0
    print(f"{path}: {len(rows)} tiles, format {'/'.join(map(str, sorted(versions)))}, {n_out} outdoor boundaries, "
          f"{n_bytes / n_out:.2f} B per boundary, {n_runs / n_out:.1f} runs per boundary")
    print(f"\n{'section':20s} {'raw B/boundary':>15s} {'zstd-' + str(BUILD_ZSTD_LEVEL) + ' alone':>15s}")
    for name, (raw, packed) in total.items():
        if raw:
            print(f"{name:20s} {raw / n_out:15.2f} {packed / n_out:15.2f}")
    rows.sort(key=lambda row: -row[0])  # the most bytes first
    shown = [name for name in SECTION_NAMES if total[name][0]]
    print(f"\nthe {min(k, len(rows))} largest tiles (sections compressed alone, B per boundary):")
    print(f"{'tile':>16s} {'B/boundary':>10s} {'outdoor':>8s} {'edges':>6s} {'runs/b':>7s}  " + "  ".join(shown))
    for size, tile, h, sizes in rows[:k]:
        print(f"{f'{tile.z}/{tile.x}/{tile.y}':>16s} {size / h.n_outdoor:10.2f} {h.n_outdoor:8d} {h.n_edges:6d} {h.n_runs / h.n_outdoor:7.1f}  "
              + "  ".join(f"{sizes[name][1] / h.n_outdoor:{len(name)}.2f}" if name in sizes else f"{'-':>{len(name)}s}"
                          for name in shown))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source", choices=SOURCES, default="canyon")
    ap.add_argument("--tiles", type=int, default=12, help="at most this many tiles (the fullest)")
    ap.add_argument("--v2-candidates", action="store_true",
                    help="also the run streams predicted from a neighbouring point, three ways (measured, not adopted)")
    ap.add_argument("--archive", type=Path, help="where the bytes of this archive go, section by section (instead of "
                                                  "--source)")
    args = ap.parse_args()
    if args.archive is not None:
        if not args.archive.is_file():
            print(f"{args.archive}: no such file", file=sys.stderr)
            return 2
        return archive_sections(args.archive, args.tiles)

    t0 = time.perf_counter()
    tbs = tiles_for_source(args.source, args.tiles)
    if tbs is None:
        return 0
    n_out = sum(t.n_outdoor for t in tbs)
    print(f"source {args.source}: {len(tbs)} tiles, {n_out} outdoor boundaries, "
          f"{sum(len(t.run_lengths) for t in tbs) / n_out:.1f} runs per boundary, "
          f"{np.mean([len(np.unique(t.run_edges)) for t in tbs]):.0f} edges per tile "
          f"(prepared in {time.perf_counter() - t0:.1f} s)")

    payloads = [encode_tile(t) for t in tbs]
    decoded = [decode_tile(p) for p in payloads]
    v1 = sum(len(p) for p in payloads)
    from shadowmatch.worker.build import BUILD_ZSTD_LEVEL  # type: ignore[import-not-found]

    v1_build = sum(len(encode_tile(t, level=BUILD_ZSTD_LEVEL)) for t in tbs)
    alt = per_azimuth_sizes(decoded)
    print()
    print(f"{'encoding':52s} {'B/boundary':>10s} {'× vs raw':>9s}  distances")
    rows = [
        ("raw uint8 per 1° azimuth", alt["raw"], "no"),
        ("per-azimuth 0.5° uint8 + zstd-19", alt["el_zstd"], "no"),
        ("per-azimuth 0.5° uint8, delta + zstd-19", alt["el_delta_zstd"], "no"),
        ("per-azimuth el + 0.1 m dist, delta + zstd-19", alt["el_dist_delta_zstd"], "yes (0.1 m)"),
        ("v1: runs of winning edges + edge table (zstd-19)", v1, "yes (exact)"),
        (f"v1, zstd-{BUILD_ZSTD_LEVEL} (the build's level)", v1_build, "yes (exact)"),
    ]
    for name, size, dist in rows:
        print(f"{name:52s} {size / n_out:10.2f} {alt['raw'] / size:8.1f}×  {dist}")

    if args.v2_candidates:
        nb = neighbour_prediction_sizes(tbs, BUILD_ZSTD_LEVEL)
        print(f"\nrun streams only, zstd-{BUILD_ZSTD_LEVEL}, B/boundary: as v1 {nb['v1'] / n_out:.2f}; predicted from the "
              f"point above: bins copied {nb['copy'] / n_out:.2f}, run starts as offsets {nb['starts'] / n_out:.2f}, "
              f"edges as offsets in its run list {nb['offsets'] / n_out:.2f}")

    # Speed, one core. CPU time of this process (time.process_time), best of `reps`, because the
    # machine is shared; the per-azimuth zstd decode is the baseline measured in the same run.
    reps = 3
    clock = time.process_time

    def rate(fn) -> float:
        best = float("inf")
        for _ in range(reps):
            t = clock()
            fn()
            best = min(best, clock() - t)
        return n_out / best

    enc = rate(lambda: [encode_tile(tb) for tb in tbs])
    enc_build = rate(lambda: [encode_tile(tb, level=BUILD_ZSTD_LEVEL) for tb in tbs])
    cctx = zstandard.ZstdCompressor(level=19)
    base_blobs = []
    for d in decoded:
        q = np.clip(np.rint(d.el_deg * 2), 0, 180).astype(np.uint8)
        base_blobs.append((cctx.compress(np.diff(q.astype(np.int16), axis=1, prepend=0).astype(np.uint8).tobytes()),
                           q.shape))
    dctx = zstandard.ZstdDecompressor()

    def base_decode() -> None:
        for blob, shape in base_blobs:
            q = np.frombuffer(dctx.decompress(blob), dtype=np.uint8).reshape(shape)
            _ = np.cumsum(q, axis=1, dtype=np.uint8).astype(np.float32) * np.float32(0.5)

    base = rate(base_decode)
    dec_el = rate(lambda: [decode_tile(p).el_deg for p in payloads])
    dec_all = rate(lambda: [(lambda d: (d.el_deg, d.dist_m))(decode_tile(p)) for p in payloads])

    def numpy_atan_el(d) -> np.ndarray:  # the decoder's elevations before the fast arctangent
        t = np.maximum(d._expand(d._el_pair), np.float32(0.0))
        np.arctan(t, out=t)
        t *= np.float32(180.0 / np.pi)
        return t

    dec_np = rate(lambda: [numpy_atan_el(decode_tile(p)) for p in payloads])
    from shadowmatch.core.tiles import fastdecode

    compiled = fastdecode.available()
    os.environ["SHADOWMATCH_DECODER"] = "numpy"
    dec_numpy = rate(lambda: [decode_tile(p).el_deg for p in payloads])
    del os.environ["SHADOWMATCH_DECODER"]
    print()
    print("speed on one core (CPU time, best of 3):")
    print(f"encode v1 (zstd-19)                 {enc:12,.0f} boundaries/s")
    print(f"encode v1 (zstd-{BUILD_ZSTD_LEVEL}, the build's)    {enc_build:12,.0f} boundaries/s   "
          f"({enc_build / enc:.1f}× zstd-19)")
    print(f"decode baseline: per-azimuth zstd   {base:12,.0f} boundaries/s   (elevations only, 0.5° steps)")
    print(f"decode v1, elevations               {dec_el:12,.0f} boundaries/s   ({dec_el / base:.2f}× baseline; target ≥ 300,000; "
          f"{'compiled, numba' if compiled else 'numpy: numba is not installed'})")
    print(f"decode v1, elevations, numpy path   {dec_numpy:12,.0f} boundaries/s   ({dec_numpy / base:.2f}× baseline; "
          f"the compiled path {dec_el / dec_numpy:.2f}× this)")
    print(f"decode v1, elevations + distances   {dec_all:12,.0f} boundaries/s   ({dec_all / base:.2f}× baseline)")
    print(f"decode v1, elevations, numpy arctan {dec_np:12,.0f} boundaries/s   ({dec_np / base:.2f}× baseline; "
          f"the fast arctangent: {dec_el / dec_np:.2f}×)")
    print(f"v1 bytes per outdoor boundary  {v1 / n_out:12.2f}            (zstd-19; "
          f"{v1_build / n_out:.2f} at the build's zstd-{BUILD_ZSTD_LEVEL}; target ≤ 20, goal 14, incl. distances)")
    merge_report(tbs, n_out, rate)
    format_2_report(tbs, n_out, rate, BUILD_ZSTD_LEVEL)
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
