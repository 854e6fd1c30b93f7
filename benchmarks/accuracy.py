"""Accuracy of every method side by side, with the conventional fix on the same epochs.

Datasets (each skips cleanly when its data or the worker is missing):

1. **drive** — the real u-blox drive through Tsim Sha Tsui, 2019 (RINEX 3.03 GPS + BeiDou, HKSC broadcast
   navigation; ``hk_tst/drive_2019``): the whole drive (1,760 epochs) is matched, errors are counted on the
   117 epochs with truth (``groundTruth_TST_part1.csv``). Cross-street = across the direction of travel
   (the truth's heading; while the car stands, the heading of the nearest moving epoch).
2. **static** — the real u-blox static recording in Tsim Sha Tsui, 2020 (``hk_tst/static_2020``, 986 epochs):
   one truth point for all epochs; cross-street from the skymask's street axis at the truth.
3. **sim** — paired static sites on both footpaths of the worker's synthetic city (simulated C/N0 and
   pseudoranges with NLOS delays; ``shadowmatch.evaluation.simulation``).

Rows: the conventional fix; every scoring scheme on visibility alone (ranging off); the ranging likelihood
on; self-calibration on and off; the causal filters (grid, particle) and the forward–backward smoother.

**Integrity, on every epoch** (``--only integrity``, also part of the full run): every real recording matched
whole with ``shadowmatch match``'s defaults (no height option: the datum is automatic) and with the real-time
grid filter — the drive, the static point, and the Tokyo drive, whose model we do not have (matched against
the Tsim Sha Tsui archive, where every epoch is outside the coverage, and its conventional fix checked
against its truth). Truth-free: fixes per quality level; each fix's distance to its own conventional fix
(median, p95, max); ``good``/``fair`` fixes beyond 60 m and 100 m from it; the longest run of epochs whose fix
and conventional fix have disjoint 95 % disks ("away from the evidence"); availability inside the archive
(epochs whose conventional fix lies in a tile of the archive that got a shadow-matching fix). With truth,
per quality level: epochs, cross-street RMS, ≤ 5 m across, and how often the 95 % radius holds the truth.
Columns: horizontal RMS (and its ratio to the conventional fix's), cross-street RMS, |cross| ≤ 2 m and
≤ 5 m, the share of epochs whose 95 % radius holds the truth, the share whose search circle about the
initial fix holds the truth, and the CPU time per epoch (one core: BLAS threads are set to 1 here; the
self-calibration's own time is printed under each table, not counted in the rows).

Which data chose each default (docs/matching.md has the figures): ``filter_error_corr_s`` = 10 s and
``sigma_floor_m`` = 1.0 on the static recording; ranging's ``pr_sigma0_m``/``nlos_delay_m``/C/N0 model are
learnt per run by self-calibration (no truth); everything is then reported on the drive and the simulation
as well, which chose nothing.

Run: ``python benchmarks/accuracy.py [--quick] [--only drive|static|sim] [--out DIR] [--tile-format 1|2] [--run-tolerance-deg DEG]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # one core (before numpy is imported)
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import json
import math
import sys
import tempfile
import time
from collections import defaultdict
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from shadowmatch.core.errors import MatchError
from shadowmatch.core.geodesy import geodetic_to_enu
from shadowmatch.core.match.calibration import calibrate
from shadowmatch.core.match.fix import Fix
from shadowmatch.core.match.matching import MatchConfig, match_epochs
from shadowmatch.core.match.street import StreetFrame
from shadowmatch.core.match.uncertainty import radius95_m
from shadowmatch.core.obs.observations import Epoch
from shadowmatch.core.tiles.archive import ArchiveReader
from shadowmatch.tools.datapaths import shared_data_dir

REPO = Path(__file__).resolve().parents[1]
DATA = shared_data_dir(REPO)
CACHE = Path(os.environ.get("SHADOWMATCH_BENCH_CACHE", Path(tempfile.gettempdir()) / "shadowmatch-bench"))

# (label, config overrides, calibrate first)
METHODS: list[tuple[str, dict[str, Any], bool]] = [
    ("ss22", {"scheme": "ss22", "ranging": "off"}, False),
    ("ss23", {"scheme": "ss23", "ranging": "off"}, False),
    ("ss32", {"scheme": "ss32", "ranging": "off"}, False),
    ("ss33", {"scheme": "ss33", "ranging": "off"}, False),
    ("prob", {"scheme": "prob", "ranging": "off"}, False),
    ("gn", {"scheme": "gn", "ranging": "off"}, False),
    ("prob + grid (no ranging)", {"ranging": "off", "filter": "grid"}, False),
    ("prob + smoother (no ranging)", {"ranging": "off", "filter": "smoother"}, False),
    ("ss33 + ranging", {"scheme": "ss33"}, False),
    ("prob + ranging", {}, False),
    ("prob + ranging + cal", {}, True),
    ("prob + ranging + grid", {"filter": "grid"}, False),
    ("prob + ranging + cal + grid", {"filter": "grid"}, True),
    ("prob + ranging + cal + particle", {"filter": "particle"}, True),
    ("prob + ranging + smoother", {"filter": "smoother"}, False),
    ("prob + ranging + cal + smoother (default batch)", {"filter": "smoother"}, True),
]


RUN_TOLERANCE_DEG: float | None = None
"""``--run-tolerance-deg``: the archives' run merging (None: the build's default; 0: the exact runs)."""
TILE_FORMAT: int | None = None
"""``--tile-format``: the archives' tile format (None: the build's default)."""


def _build(name: str, make_model: Any) -> Path | None:
    try:
        from shadowmatch.worker.build import (
            DEFAULT_TILE_FORMAT,
            KERNEL_VERSION,
            build_archive,
            default_run_tolerance_deg,
        )
    except ImportError as exc:
        print(f"  skipped: worker dependencies missing ({exc})")
        return None
    CACHE.mkdir(parents=True, exist_ok=True)
    fmt = DEFAULT_TILE_FORMAT if TILE_FORMAT is None else TILE_FORMAT
    tol = default_run_tolerance_deg(fmt) if RUN_TOLERANCE_DEG is None else RUN_TOLERANCE_DEG
    # one cached archive per format, run tolerance and kernel version (an older kernel's tiles are not reused)
    path = CACHE / f"{name}-v{fmt}-runs{tol:g}-k{KERNEL_VERSION}.pmtiles"
    if not path.exists():
        t = time.perf_counter()
        build_archive(make_model(), path, progress=False, run_tolerance_deg=tol, tile_format=fmt)
        print(f"  built {path} in {time.perf_counter() - t:.0f} s")
    return path


def _metrics(fixes: list[Fix], lat: np.ndarray, lon: np.ndarray, axis_deg: np.ndarray, *, init: bool = False,
             init_r95_m: list[float | None] | None = None) -> dict[str, Any]:
    """Errors of ``fixes`` (or of their initial fixes, whose 95 % radii are ``init_r95_m``) against truth
    rows (lat, lon) and street axes."""
    h, cr, cov, ins = [], [], [], []
    r95s = init_r95_m if init_r95_m is not None else [None] * len(fixes)
    for f, la, lo, ax, r95 in zip(fixes, lat, lon, axis_deg, r95s, strict=True):
        plat, plon = (f.init_lat_deg, f.init_lon_deg) if init else (f.lat_deg, f.lon_deg)
        if plat is None or plon is None or (not init and not f.ok):
            continue
        de, dn, _ = geodetic_to_enu(plat, plon, 0.0, la, lo, 0.0)
        d = math.hypot(float(de), float(dn))
        h.append(d)
        cr.append(float(StreetFrame(float(ax)).to_along_across(float(de), float(dn))[1]))
        if not init and f.radius95_m is not None:
            cov.append(d <= f.radius95_m)
        if init and r95 is not None:
            cov.append(d <= r95)
        if not init and f.search_radius_m is not None and f.init_lat_deg is not None:
            ie, inn, _ = geodetic_to_enu(la, lo, 0.0, f.init_lat_deg, f.init_lon_deg, 0.0)
            ins.append(math.hypot(float(ie), float(inn)) <= f.search_radius_m)
    h_a, c_a = np.asarray(h), np.abs(np.asarray(cr))
    n = len(fixes)

    def pct(x: list[bool] | np.ndarray) -> float | None:
        return float(np.mean(x) * 100.0) if len(x) else None

    return {
        "n": n, "n_fix": len(h), "h_rms_m": float(np.sqrt(np.mean(h_a**2))) if len(h) else None,
        "cross_rms_m": float(np.sqrt(np.mean(c_a**2))) if len(h) else None,
        "le2_cross_pct": pct(c_a <= 2.0), "le5_cross_pct": pct(c_a <= 5.0),
        "le2_h_pct": pct(h_a <= 2.0), "le5_h_pct": pct(h_a <= 5.0),
        "cov95_pct": pct(cov), "in_search_pct": pct(ins),
    }


def _run(name: str, epochs: list[Epoch], tracks: list[list[int]], eval_idx: list[int], src: ArchiveReader,
         lat: np.ndarray, lon: np.ndarray, axis: np.ndarray, base: dict[str, Any],
         methods: list[tuple[str, dict[str, Any], bool]]) -> dict[str, dict[str, Any]]:
    """Every method on ``epochs`` (matched per track), metrics on ``eval_idx`` against truth rows."""
    res: dict[str, dict[str, Any]] = {}
    cal_cache: dict[str, Any] = {}
    for label, kw, cal in methods:
        cfg = MatchConfig(**{"calibrate": "off", "filter": "none", **base, **kw})
        t_cpu = time.process_time()
        note = ""
        if cal:
            try:
                if "cal" not in cal_cache:
                    cal_cache["cal"] = calibrate(epochs, src, MatchConfig(**{"calibrate": "off", **base}))
                    cal_cache["cpu"] = time.process_time() - t_cpu
                    cal_cache["first"] = label
                cfg = cal_cache["cal"].apply(cfg)
            except MatchError as exc:
                note = f"calibration failed: {exc}"
        fixes: list[Fix | None] = [None] * len(epochs)
        single = cfg.filter.kind == "none"
        for tr in tracks:
            idx = [i for i in tr if i in set(eval_idx)] if single else tr
            for i, f in zip(idx, match_epochs([epochs[i] for i in idx], src, cfg), strict=True):
                fixes[i] = f
        cpu = time.process_time() - t_cpu - (cal_cache.get("cpu", 0.0) if cal and cal_cache.get("first") == label else 0.0)
        n_matched = sum(f is not None for f in fixes)
        sel = [fixes[i] for i in eval_idx]
        if "conventional" not in res:
            conv = [i for i in eval_idx if fixes[i] is not None]
            r95 = [radius95_m(np.asarray(epochs[i].fix.cov_matrix_m2())[:2, :2]) if epochs[i].fix is not None
                   else None for i in conv]
            res["conventional"] = _metrics([fixes[i] for i in conv], lat, lon, axis, init=True, init_r95_m=r95)
        m = _metrics([f for f in sel if f is not None], lat, lon, axis)
        m["cpu_ms_per_epoch"] = cpu / max(1, n_matched) * 1e3
        if note:
            m["note"] = note
        res[label] = m
        print(f"  {label}: done ({m['cpu_ms_per_epoch']:.1f} ms/epoch)", flush=True)
    if "cal" in cal_cache:
        res["_calibration"] = {"cpu_s": cal_cache["cpu"], **cal_cache["cal"].model_dump(mode="json")}
    return res


def _table(title: str, res: dict[str, dict[str, Any]]) -> None:
    conv = res.get("conventional", {}).get("h_rms_m")
    print(f"\n{title}\n")
    print("| method | h RMS [m] | × conv | cross RMS [m] | ≤2 m cross [%] | ≤5 m cross [%] | ≤2 m h [%] "
          "| 95 % radius holds truth [%] | truth in search [%] | CPU [ms/epoch] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")

    def f(v: Any, fmt: str = "{:.2f}") -> str:
        return "-" if v is None else fmt.format(v)

    for label, m in res.items():
        if label.startswith("_"):
            continue
        ratio = (m["h_rms_m"] / conv) if (conv and m.get("h_rms_m") is not None) else None
        print(f"| {label} | {f(m['h_rms_m'])} | {f(ratio)} | {f(m['cross_rms_m'])} | {f(m['le2_cross_pct'], '{:.1f}')} | "
              f"{f(m['le5_cross_pct'], '{:.1f}')} | {f(m['le2_h_pct'], '{:.1f}')} | {f(m.get('cov95_pct'), '{:.1f}')} | "
              f"{f(m.get('in_search_pct'), '{:.1f}')} | {f(m.get('cpu_ms_per_epoch'), '{:.1f}')} |")
    if "_calibration" in res:
        c = res["_calibration"]
        print(f"\nself-calibration ({c['cpu_s']:.1f} s CPU): P(LOS)=½ at {c['cn0_model']['provenance'].get('cn0_at_p50_dbhz')} dB-Hz, "
              f"p_untracked {c['p_untracked']:.2f}, pr_sigma0 {c['pr_sigma0_m']:.2f} m, NLOS delay {c['nlos_delay_m']:.1f} m")


def _tst_archive() -> ArchiveReader | None:
    kml = DATA / "hk_tst" / "model" / "demo_HK_TST_fix.kml"
    if not kml.exists():
        print(f"  skipped: data not found under {DATA}")
        return None
    try:
        from shadowmatch.worker.loaders import load_model
    except ImportError as exc:
        print(f"  skipped: {exc}")
        return None
    path = _build("hk_tst", lambda: load_model(kml))
    return ArchiveReader(path) if path else None


def _files(folder: Path) -> tuple[list[Path], list[Path], Path]:
    """A recording's RINEX observation files, navigation files and ground-truth CSV, found by content and
    name (``groundTruth*.csv``) so that another recording of the same layout runs unchanged."""
    from shadowmatch.core.obs.obsio import detect_format, is_navigation_file

    obs: list[Path] = []
    navs: list[Path] = []
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() not in (".csv", ".pos", ".md", ".txt"):
            try:
                if is_navigation_file(p):
                    navs.append(p)
                elif detect_format(p) == "rinex":
                    obs.append(p)
            except Exception:
                continue
    truth = sorted(folder.glob("groundTruth*.csv"))
    if not obs or not navs or not truth:
        raise FileNotFoundError(f"{folder}: needs RINEX observation and navigation files and a groundTruth*.csv")
    return obs, navs, truth[0]


def drive(args: argparse.Namespace, out: dict[str, Any]) -> None:
    print("\n== real drive, Tsim Sha Tsui 2019 (u-blox, GPS + BeiDou) ==")
    d = DATA / "hk_tst" / "drive_2019"
    if not d.is_dir():
        print(f"  skipped: {d} not found")
        return
    src = _tst_archive()
    if src is None:
        return
    from shadowmatch.core.obs.obsio import read_observations

    obs, navs, truth = _files(d)
    epochs = read_observations(obs, nav=navs)
    idx, truth_lat, truth_lon, axis = _drive_truth(epochs, truth)
    lo, hi = (idx[0] - 60, idx[-1] + 61) if args.quick else (0, len(epochs))
    eps = epochs[max(0, lo):hi]
    off = max(0, lo)
    print(f"  {len(epochs)} epochs read, {len(eps)} matched, {len(idx)} with truth")
    res = _run("drive", eps, [list(range(len(eps)))], [i - off for i in idx], src, truth_lat, truth_lon, axis,
               {"motion": "drive", "height_offset_m": 2.9}, METHODS)
    _table(f"real drive, TST 2019: errors on the {len(idx)} epochs with truth (cross = across the direction of travel)", res)
    out["drive"] = res
    src.close()


def static(args: argparse.Namespace, out: dict[str, Any]) -> None:
    print("\n== real static, Tsim Sha Tsui 2020 (u-blox) ==")
    d = DATA / "hk_tst" / "static_2020"
    if not d.is_dir():
        print(f"  skipped: {d} not found")
        return
    src = _tst_archive()
    if src is None:
        return
    from shadowmatch.core.match.street import street_axis_from_skymask
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.evaluation.simulation import boundary_at

    obs, navs, truth = _files(d)
    epochs = read_observations(obs, nav=navs)
    if args.quick:
        epochs = epochs[::5]
    gt = np.loadtxt(truth, delimiter=",", ndmin=2)  # TOW columns, then lat, lon, h: one static point
    lat_t, lon_t = float(np.mean(gt[:, 2])), float(np.mean(gt[:, 3]))
    b = boundary_at(src, lat_t, lon_t)
    ax = street_axis_from_skymask(b[0]) if b is not None else 0.0
    n = len(epochs)
    res = _run("static", epochs, [list(range(n))], list(range(n)), src, np.full(n, lat_t), np.full(n, lon_t),
               np.full(n, ax), {"motion": "static", "height_offset_m": 2.9}, METHODS)
    _table(f"real static, TST 2020 ({n} epochs)", res)
    out["static"] = res
    src.close()


def sim(args: argparse.Namespace, out: dict[str, Any]) -> None:
    print("\n== simulated: synthetic city, paired footpath sites ==")
    try:
        from shadowmatch.worker.synthetic import synthetic_city
    except ImportError as exc:
        print(f"  skipped: {exc}")
        return
    from shadowmatch.evaluation.simulation import simulate, synthetic_footpath_sites

    city = synthetic_city()
    path = _build("synthetic_city", lambda: city.model)
    if path is None:
        return
    src = ArchiveReader(path)
    sites, axes, sides = synthetic_footpath_sites(city, spacing_m=35.0)
    k = 4 if args.quick else 10
    s = simulate(src, [[p] * k for p in sites], datetime(2024, 5, 1, 2, 0, tzinfo=UTC), 30.0, seed=args.seed,
                 headings_deg=[[a] * k for a in axes], sides=sides)
    groups: dict[int, list[int]] = defaultdict(list)
    for i, r in enumerate(s.truth):
        groups[r.site].append(i)
    lat = np.array([r.lat_deg for r in s.truth])
    lon = np.array([r.lon_deg for r in s.truth])
    ax = np.array([r.street_azimuth_deg for r in s.truth])
    print(f"  {len(groups)} sites x {k} epochs")
    res = _run("sim", s.epochs, list(groups.values()), list(range(len(s.epochs))), src, lat, lon, ax,
               {"motion": "static"}, METHODS)
    _table(f"simulated paired footpath sites ({len(groups)} sites × {k} epochs, 30 s apart)", res)
    out["sim"] = res
    src.close()


def _dist_m(lat_a: float, lon_a: float, lat_b: float, lon_b: float) -> float:
    de, dn, _ = geodetic_to_enu(lat_b, lon_b, 0.0, lat_a, lon_a, 0.0)
    return math.hypot(float(de), float(dn))


def truth_free(epochs: list[Epoch], fixes: list[Fix], src: ArchiveReader) -> dict[str, Any]:
    """The truth-free integrity figures of one matched recording (see the module docstring)."""
    levels: dict[str, int] = defaultdict(int)
    dist: list[float] = []
    far60 = far100 = 0
    run = longest = 0
    inside = inside_fixed = 0
    scheme = src.scheme
    for e, f in zip(epochs, fixes, strict=True):
        levels[f.quality if f.ok else "none"] += 1
        shadow = f.ok and f.quality in ("good", "fair", "poor")
        if e.fix is not None:
            tid, _ = scheme.nearest_point(e.fix.lon_deg, e.fix.lat_deg)
            if tid in src:
                inside += 1
                inside_fixed += shadow
        away = False
        if shadow and e.fix is not None and f.lat_deg is not None and f.lon_deg is not None:
            d = _dist_m(e.fix.lat_deg, e.fix.lon_deg, f.lat_deg, f.lon_deg)
            dist.append(d)
            if f.quality in ("good", "fair"):
                far60 += d > 60.0
                far100 += d > 100.0
            r_spp = radius95_m(np.asarray(e.fix.cov_matrix_m2()))
            away = d > (f.radius95_m or 0.0) + r_spp
        run = run + 1 if away else 0
        longest = max(longest, run)
    da = np.asarray(dist)
    return {
        "epochs": len(fixes), "levels": dict(levels),
        "dist_to_conventional_m": {"median": float(np.median(da)) if len(da) else None,
                                   "p95": float(np.percentile(da, 95)) if len(da) else None,
                                   "max": float(da.max()) if len(da) else None},
        "good_fair_beyond_60_m": far60, "good_fair_beyond_100_m": far100,
        "longest_run_away_from_evidence": longest,
        "inside_archive_epochs": inside,
        "availability_inside_pct": 100.0 * inside_fixed / inside if inside else None,
    }


def by_quality(fixes: list[Fix], rows: list[int], lat: np.ndarray, lon: np.ndarray,
               axis_deg: np.ndarray) -> dict[str, dict[str, Any]]:
    """Per quality level, the fixes of the truth ``rows`` (indices into ``fixes``) against the truth."""
    out: dict[str, dict[str, Any]] = {}
    groups: dict[str, list[tuple[float, bool]]] = defaultdict(list)
    for k, i in enumerate(rows):
        f = fixes[i]
        if not f.ok or f.lat_deg is None or f.lon_deg is None:
            groups["none"].append((math.nan, False))
            continue
        de, dn, _ = geodetic_to_enu(f.lat_deg, f.lon_deg, 0.0, lat[k], lon[k], 0.0)
        cross = float(StreetFrame(float(axis_deg[k])).to_along_across(float(de), float(dn))[1])
        holds = math.hypot(float(de), float(dn)) <= (f.radius95_m or 0.0)
        groups[f.quality].append((cross, holds))
    for q, v in groups.items():
        c = np.array([x[0] for x in v])
        ok = np.isfinite(c)
        out[q] = {"n": len(v),
                  "cross_rms_m": float(np.sqrt(np.mean(c[ok] ** 2))) if ok.any() else None,
                  "le5_cross_pct": float(np.mean(np.abs(c[ok]) <= 5.0) * 100) if ok.any() else None,
                  "r95_holds_pct": float(np.mean([x[1] for x in v]) * 100) if ok.any() else None}
    return out


def _integrity_table(title: str, rows: dict[str, dict[str, Any]]) -> None:
    print(f"\n{title}\n")
    print("| recording, method | epochs | good / fair / poor / conventional / none | to conventional fix: median / p95 / max "
          "[m] | good+fair > 60 m / > 100 m | longest run away | availability inside [%] |")
    print("|---|---:|---|---|---|---:|---:|")
    for label, r in rows.items():
        lv = r["levels"]
        d = r["dist_to_conventional_m"]

        def m(v: float | None) -> str:
            return "-" if v is None else f"{v:.1f}"

        av = r["availability_inside_pct"]
        print(f"| {label} | {r['epochs']} | {lv.get('good', 0)} / {lv.get('fair', 0)} / {lv.get('poor', 0)} / "
              f"{lv.get('conventional', 0)} / {lv.get('none', 0)} | {m(d['median'])} / {m(d['p95'])} / {m(d['max'])} | "
              f"{r['good_fair_beyond_60_m']} / {r['good_fair_beyond_100_m']} | {r['longest_run_away_from_evidence']} | "
              f"{'-' if av is None else f'{av:.1f}'} ({r['inside_archive_epochs']} epochs) |")


def _quality_table(title: str, rows: dict[str, dict[str, dict[str, Any]]]) -> None:
    print(f"\n{title}\n")
    print("| recording, method | quality | epochs with truth | cross RMS [m] | ≤ 5 m across [%] | 95 % radius holds truth [%] |")
    print("|---|---|---:|---:|---:|---:|")
    for label, per in rows.items():
        for q in ("good", "fair", "poor", "conventional", "none"):
            if q in per:
                r = per[q]

                def m(v: float | None, fmt: str = "{:.2f}") -> str:
                    return "-" if v is None else fmt.format(v)

                print(f"| {label} | {q} | {r['n']} | {m(r['cross_rms_m'])} | {m(r['le5_cross_pct'], '{:.1f}')} | "
                      f"{m(r['r95_holds_pct'], '{:.1f}')} |")


def _drive_truth(epochs: list[Epoch], truth: Path) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """Rows of the drive's epochs with truth, the truth's lat/lon and the street axis (direction of travel)."""
    gt = np.loadtxt(truth, delimiter=",", ndmin=2)  # GPS week, TOW, lat, lon, h
    tow = np.array([((e.gps_millis or 0.0) / 1000.0) % 604800.0 for e in epochs])
    idx = [int(np.argmin(np.abs(tow - r[1]))) for r in gt]
    keep = [k for k, j in enumerate(idx) if abs(tow[j] - gt[k, 1]) < 0.5]
    gt = gt[keep]
    idx = [idx[k] for k in keep]
    e, n, _ = geodetic_to_enu(gt[:, 2], gt[:, 3], 0.0 * gt[:, 2], gt[0, 2], gt[0, 3], 0.0)
    de, dn = np.gradient(e), np.gradient(n)
    mv = np.flatnonzero(np.hypot(de, dn) > 0.3)
    head = np.degrees(np.arctan2(de, dn)) % 180.0
    axis = np.array([head[mv[np.argmin(np.abs(mv - k))]] for k in range(len(gt))])
    return idx, gt[:, 2], gt[:, 3], axis


def integrity(args: argparse.Namespace, out: dict[str, Any]) -> None:
    """Every real recording matched whole with the defaults: truth-free integrity and, where there is truth,
    the figures per quality level (see the module docstring)."""
    print("\n== integrity: every epoch of every real recording, defaults (no height option) ==")
    src = _tst_archive()
    if src is None:
        return
    from shadowmatch.core.match.street import street_axis_from_skymask
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.evaluation.simulation import boundary_at

    tf: dict[str, dict[str, Any]] = {}
    tq: dict[str, dict[str, dict[str, Any]]] = {}
    recs: list[tuple[str, Path, str]] = [("TST drive 2019", DATA / "hk_tst" / "drive_2019", "walk"),
                                         ("TST static 2020", DATA / "hk_tst" / "static_2020", "walk")]
    for name, folder, _ in recs:
        if not folder.is_dir():
            print(f"  {name}: skipped, {folder} not found")
            continue
        obs, navs, truth = _files(folder)
        epochs = read_observations(obs, nav=navs)
        if name.startswith("TST drive"):
            rows, lat, lon, axis = _drive_truth(epochs, truth)
        else:
            gt = np.loadtxt(truth, delimiter=",", ndmin=2)
            lt, ln = float(np.mean(gt[:, 2])), float(np.mean(gt[:, 3]))
            b = boundary_at(src, lt, ln)
            ax = street_axis_from_skymask(b[0]) if b is not None else 0.0
            rows = list(range(len(epochs)))
            lat, lon, axis = np.full(len(rows), lt), np.full(len(rows), ln), np.full(len(rows), ax)
        for method, kw in (("defaults (smoother)", {}), ("real-time grid filter", {"filter": "grid"}),
                           ("defaults, motion static", {"motion": "static"}) if "static" in name else (None, None)):
            if method is None or kw is None:
                continue
            t = time.process_time()
            fixes = match_epochs(epochs, src, MatchConfig(**kw))
            label = f"{name}, {method}"
            tf[label] = truth_free(epochs, fixes, src)
            tq[label] = by_quality(fixes, rows, lat, lon, axis)
            print(f"  {label}: {len(epochs)} epochs in {time.process_time() - t:.1f} s CPU", flush=True)
    tokyo = DATA / "tokyo_marunouchi" / "kinematic"
    if (tokyo / "rover.obs").exists():
        epochs = read_observations([tokyo / "rover.obs"], nav=[tokyo / "rover.nav"])
        fixes = match_epochs(epochs, src, MatchConfig())
        label = "Tokyo drive 2023 (no model: against the TST archive)"
        tf[label] = truth_free(epochs, fixes, src)
        ref = np.loadtxt(tokyo / "reference.csv", delimiter=",", skiprows=1)
        tow = np.array([((e.gps_millis or 0.0) / 1000.0) % 604800.0 for e in epochs])
        errs, holds = [], []
        for e in epochs:
            k = int(np.argmin(np.abs(ref[:, 0] - ((e.gps_millis or 0.0) / 1000.0) % 604800.0)))
            if e.fix is None or abs(ref[k, 0] - tow[epochs.index(e)]) > 0.5:
                continue
            d = _dist_m(ref[k, 2], ref[k, 3], e.fix.lat_deg, e.fix.lon_deg)
            errs.append(d)
            holds.append(d <= radius95_m(np.asarray(e.fix.cov_matrix_m2())))
        tf[label]["conventional_vs_truth"] = {"n": len(errs), "h_rms_m": float(np.sqrt(np.mean(np.square(errs)))),
                                              "r95_holds_pct": float(np.mean(holds) * 100)}
        print(f"  {label}: conventional fix against its truth: {len(errs)} epochs, h RMS "
              f"{tf[label]['conventional_vs_truth']['h_rms_m']:.2f} m, its 95 % radius holds the truth in "
              f"{tf[label]['conventional_vs_truth']['r95_holds_pct']:.1f} %")
    _integrity_table("integrity on every epoch (truth-free)", tf)
    _quality_table("per quality level, on the epochs with truth", tq)
    out["integrity"] = {"truth_free": tf, "by_quality": tq}
    src.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="drive: ±60 s about the truth; static: every 5th epoch")
    ap.add_argument("--only", choices=("drive", "static", "sim", "integrity"), default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="folder for accuracy.json")
    ap.add_argument("--run-tolerance-deg", type=float, default=None,
                    help="the archives' run merging (default: the build's; 0: the kernel's exact runs)")
    ap.add_argument("--tile-format", type=int, choices=(1, 2), default=None,
                    help="the archives' tile format (default: the build's)")
    args = ap.parse_args(argv)
    global RUN_TOLERANCE_DEG, TILE_FORMAT
    RUN_TOLERANCE_DEG = args.run_tolerance_deg
    TILE_FORMAT = args.tile_format
    out: dict[str, Any] = {}
    t = time.perf_counter()
    for name, fn in (("integrity", integrity), ("drive", drive), ("static", static), ("sim", sim)):
        if args.only in (None, name):
            fn(args, out)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "accuracy.json").write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
        print(f"\nwrote {args.out}/accuracy.json")
    print(f"\ntotal {time.perf_counter() - t:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
