"""Accuracy of every scoring scheme side by side (like Wang, Groves & Ziebart 2013, Figures 21/22),
with the conventional fix on the same epochs.

1. **Simulated**: paired static sites on both footpaths of every street of the worker's synthetic
   city (away from junctions), ``--sim-epochs`` epochs each, 30 s apart, synthetic GPS/Galileo/BeiDou
   constellation; initial fixes with σ 8 m across / 3 m along the street; plus a walk along both
   footpaths of two streets (moving receiver). Targets: |cross| ≤ 5 m ≥ 95 %, ≤ 2 m ≥ 75 %, cross RMS ≤ 2 m.
2. **Real**: the Tsim Sha Tsui static recording (u-blox, 986 epochs) against the archive built from
   the TST KML model; initial fixes from our RINEX + SPP (``shadowmatch.gnss``); truth: the static
   point of ``groundTruth_TST.csv`` (its rows cover the first 157 s; the receiver is static, so the
   point applies to every epoch). Street axis from the skymask at the truth.

Archives are built once with the worker (``$SHADOWMATCH_BENCH_CACHE``, default a temp folder) and
reused. Skips each part cleanly when data or worker dependencies are missing. Writes a JSON and
PNGs (success bars, a score map and a sky plot of one TST epoch) into ``--out``.
Run: ``python benchmarks/accuracy.py [--quick]``.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import tempfile
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.archive import ArchiveReader
from shadowmatch.core.fix import Fix
from shadowmatch.core.matching import MatchConfig, match_epochs
from shadowmatch.evaluation.metrics import ErrorSet, error_stats
from shadowmatch.evaluation.tables import Truth, fix_table, results_table, truth_from_rows
from shadowmatch.tools.datapaths import shared_data_dir

REPO = Path(__file__).resolve().parents[1]
DATA = shared_data_dir(Path(__file__).resolve().parents[1])
CACHE = Path(os.environ.get("SHADOWMATCH_BENCH_CACHE", Path(tempfile.gettempdir()) / "shadowmatch-bench"))

SCHEMES: list[tuple[str, dict[str, Any]]] = [
    ("ss22", {"scheme": "ss22"}),
    ("ss23", {"scheme": "ss23"}),
    ("ss32", {"scheme": "ss32"}),
    ("ss33", {"scheme": "ss33"}),
    ("prob", {"scheme": "prob"}),
    ("prob (Ng: tracked only)", {"scheme": "prob", "p_untracked": None}),
    ("gn", {"scheme": "gn"}),
    ("ss33 + prior", {"scheme": "ss33", "prior": "initial"}),
    ("prob + prior", {"scheme": "prob", "prior": "initial"}),
    ("ss32 + grid", {"scheme": "ss32", "filter": "grid"}),
    ("ss33 + grid", {"scheme": "ss33", "filter": "grid"}),
    ("prob + grid", {"scheme": "prob", "filter": "grid"}),
    ("prob + particle", {"scheme": "prob", "filter": "particle"}),
]


def _build(name: str, make_model: Any) -> Path | None:
    try:
        from shadowmatch.worker.build import build_archive
    except ImportError as exc:
        print(f"  skipped: worker dependencies missing ({exc})")
        return None
    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"{name}.pmtiles"
    if not path.exists():
        t = time.perf_counter()
        build_archive(make_model(), path, progress=False)
        print(f"  built {path} in {time.perf_counter() - t:.0f} s")
    return path


def _stats(truth: Truth, fixes: list[Fix], axis: np.ndarray, init: bool = False) -> dict[str, Any]:
    """The toolkit's statistics of ``fixes`` (or of their initial fixes), fix ``i`` against truth row ``i``."""
    ft = fix_table(fixes)
    lat, lon = (ft.init_lat_deg, ft.init_lon_deg) if init else (ft.lat_deg, ft.lon_deg)
    return error_stats(ErrorSet.compute(truth, np.arange(len(fixes)), lat, lon, axis))


def _run_all(epochs: list[Any], groups: list[list[int]], src: Any, truth: Truth, axis: np.ndarray,
             base: dict[str, Any], schemes: list[tuple[str, dict[str, Any]]]) -> dict[str, dict[str, Any]]:
    """Every scheme on every group of epochs (a group: one site's or one walk's epochs)."""
    res: dict[str, dict[str, Any]] = {}
    timing: dict[str, float] = {}
    first: list[Fix] | None = None
    for label, kw in schemes:
        cfg = MatchConfig(**{**base, **kw})
        fixes: list[Fix | None] = [None] * len(epochs)
        t = time.perf_counter()
        for g in groups:
            for i, f in zip(g, match_epochs([epochs[i] for i in g], src, cfg), strict=True):
                fixes[i] = f
        timing[label] = (time.perf_counter() - t) / len(epochs) * 1e3
        done = [f for f in fixes if f is not None]
        if first is None:
            first = done
            res["conventional"] = _stats(truth, done, axis, init=True)
        res[label] = _stats(truth, done, axis)
        res[label]["ms_per_epoch"] = timing[label]
    return res


def _table(title: str, res: dict[str, dict[str, Any]]) -> None:
    """The toolkit's paper-style table (one column per method), as Markdown."""
    print()
    print(results_table(res, caption=title, markdown=True))


def simulated(args: argparse.Namespace, out: dict[str, Any]) -> None:
    print("\n== simulated: synthetic city, paired footpath sites ==")
    try:
        from shadowmatch.worker.synthetic import synthetic_city
    except ImportError as exc:
        print(f"  skipped: {exc}")
        return
    from shadowmatch.evaluation.simulate import simulate, synthetic_footpath_sites, walk_path

    city = synthetic_city()
    path = _build("synthetic_city", lambda: city.model)
    if path is None:
        return
    src = ArchiveReader(path)
    sites, axes, sides = synthetic_footpath_sites(city, spacing_m=args.site_spacing_m)
    n = args.sim_epochs
    sim = simulate(src, [[s] * n for s in sites], datetime(2024, 5, 1, 2, 0, tzinfo=UTC), 30.0, seed=args.seed,
                   headings_deg=[[a] * n for a in axes], sides=sides)
    truth = truth_from_rows(sim.truth)
    groups: dict[int, list[int]] = defaultdict(list)
    for i, r in enumerate(sim.truth):
        groups[r.site].append(i)
    print(f"  {len(groups)} sites ({len(sites) // 2} pairs nominal), {len(sim.epochs)} epochs")
    res = _run_all(sim.epochs, list(groups.values()), src, truth, truth.street_azimuth_deg,
                   {"motion": "static"}, SCHEMES)
    _table(f"simulated static sites ({len(groups)} sites x {n} epochs, 30 s apart)", res)
    out["simulated_static"] = res
    # moving: both footpaths of the first two streets, 1.4 m/s
    tracks, heads = [], []
    for st in city.streets[:2]:
        for side in ("left", "right"):
            fp = st.footpaths_lonlat[side]
            pts = [(float(fp[0][1]), float(fp[0][0])), (float(fp[1][1]), float(fp[1][0]))]
            if side == "right":
                pts = pts[::-1]
            pos, _ = walk_path(pts, 1.4, 1.0)
            tracks.append(pos)
            heads.append([st.axis_az_deg % 180.0] * len(pos))
    walk = simulate(src, tracks, datetime(2024, 5, 1, 4, 0, tzinfo=UTC), 1.0, seed=args.seed + 1, headings_deg=heads)
    wt = truth_from_rows(walk.truth)
    wg: dict[int, list[int]] = defaultdict(list)
    for i, r in enumerate(walk.truth):
        wg[r.site].append(i)
    wres = _run_all(walk.epochs, list(wg.values()), src, wt, wt.street_azimuth_deg, {"motion": "walk"},
                    [s for s in SCHEMES if "particle" in s[0] or "grid" in s[0] or s[0] in ("ss32", "ss33", "prob")])
    _table(f"simulated walk (both footpaths of 2 streets, {len(walk.epochs)} epochs at 1 Hz, 1.4 m/s)", wres)
    out["simulated_walk"] = wres
    src.close()


def real_tst(args: argparse.Namespace, out: dict[str, Any]) -> None:
    print("\n== real: Tsim Sha Tsui static recording (u-blox), TST KML model ==")
    d = DATA / "hk_tst" / "static_2020"
    kml = DATA / "hk_tst" / "model" / "demo_HK_TST_fix.kml"
    if not (d.is_dir() and kml.exists()):
        print(f"  skipped: data not found under {DATA}")
        return
    try:
        from shadowmatch.worker.loaders import load_model
    except ImportError as exc:
        print(f"  skipped: {exc}")
        return
    from shadowmatch.evaluation.simulate import boundary_at
    from shadowmatch.evaluation.tables import read_truth_csv
    from shadowmatch.gnss import read_observations

    path = _build("hk_tst", lambda: load_model(kml))
    if path is None:
        return
    src = ArchiveReader(path)
    try:
        epochs = read_observations([d / "2020_06_03_TST_03.obs"], nav=sorted(glob.glob(str(d / "hksc155*.20[nglb]"))))
    except Exception as exc:
        print(f"  skipped: cannot read the RINEX observations ({exc})")
        return
    if args.quick:
        epochs = epochs[::5]
    gt = read_truth_csv(d / "groundTruth_TST.csv")
    lat_t, lon_t = float(np.mean(gt.lat_deg)), float(np.mean(gt.lon_deg))
    b = boundary_at(src, lat_t, lon_t)
    from shadowmatch.core.street import street_axis_from_skymask

    axis_deg = street_axis_from_skymask(b[0]) if b is not None else float("nan")
    n = len(epochs)
    truth = Truth(np.array([(e.gps_millis or 0) / 1000.0 for e in epochs]), np.full(n, lat_t), np.full(n, lon_t),
                  np.full(n, float(np.mean(gt.h_m))), np.full(n, axis_deg), np.zeros(n, np.int64), np.zeros(n, np.int64))
    with_fix = [e for e in epochs if e.fix is not None]
    print(f"  {n} epochs ({len(with_fix)} with an SPP fix), street axis from the skymask {axis_deg:.1f} deg, "
          f"truth {lat_t:.7f}, {lon_t:.7f}")
    cn0 = np.array([s.cn0_dbhz for e in epochs for s in e.satellites if s.tracked and s.cn0_dbhz is not None])
    print(f"  C/N0 of tracked signals: median {np.median(cn0):.0f}, share >= 40 dB-Hz {np.mean(cn0 >= 40) * 100:.0f} %")
    res = _run_all(epochs, [list(range(n))], src, truth, truth.street_azimuth_deg,
                   {"motion": "static", "height_offset_m": 2.9}, SCHEMES)
    _table(f"real TST static ({n} epochs, 1 Hz)", res)
    out["real_tst"] = res
    if args.out:
        _tst_plots(args, epochs, src, (lat_t, lon_t), b)
    src.close()


def _tst_plots(args: argparse.Namespace, epochs: list[Any], src: Any, truth: tuple[float, float], b: Any) -> None:
    from shadowmatch.core.matching import match_scored, score_epoch
    from shadowmatch.evaluation.plots import plot_epoch_skyplot, plot_score_map

    ep = epochs[len(epochs) // 2]
    cfg = MatchConfig(scheme="ss33")
    es = score_epoch(ep, src, cfg)
    if es.ok:
        plot_score_map(es, args.out / "tst_score_map_ss33.png", truth_latlon=truth, fix=match_scored(es, cfg),
                       title=f"TST {ep.utc:%H:%M:%S}: SS33 candidate scores")
    if b is not None:
        plot_epoch_skyplot(ep, b[0], args.out / "tst_skyplot.png", threshold_dbhz=40.0,
                           title=f"TST boundary at the truth, {ep.utc:%H:%M:%S}; weak < 40 dB-Hz")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer epochs (every 5th TST epoch, 4 per site)")
    ap.add_argument("--sim-epochs", type=int, default=None, help="epochs per simulated site (default 10)")
    ap.add_argument("--site-spacing-m", type=float, default=35.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="folder for JSON and PNGs")
    ap.add_argument("--only", choices=("sim", "real"), default=None)
    args = ap.parse_args(argv)
    if args.sim_epochs is None:
        args.sim_epochs = 4 if args.quick else 10
    out: dict[str, Any] = {}
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    if args.only in (None, "sim"):
        simulated(args, out)
    if args.only in (None, "real"):
        real_tst(args, out)
    if args.out:
        from shadowmatch.evaluation.plots import plot_success_bars

        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "accuracy.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        for key, res in out.items():
            keep = {k: v for k, v in res.items() if k in ("conventional", "ss22", "ss23", "ss32", "ss33", "prob", "gn",
                                                         "ss33 + grid", "prob + grid")}
            plot_success_bars(keep, args.out / f"success_{key}.png", title=f"cross-street success rates: {key}")
        print(f"\nwrote {args.out}/accuracy.json and PNGs")
    print(f"\ntotal {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
