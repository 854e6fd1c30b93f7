"""``shadowmatch demo [--out DIR] [--quick]``: the whole system end to end, in one command.

1. build the synthetic city's skymask archive with the worker (and the real Tsim Sha Tsui model's,
   when ``../shared/data`` or ``$SHADOWMATCH_DATA`` is there);
2. start the server (a real uvicorn process on 127.0.0.1, a free port);
3. cache the city's region with the client SDK (resumable, verified);
4. simulate walks along both footpaths of several streets (``shadowmatch.evaluation.simulate``);
5. match every epoch on the device, with every scoring scheme, through the SDK (offline);
   check a few against the server's ``/v1/match``;
6. print the paper-style table (schemes side by side vs. the conventional fix) and write plots
   (score map, sky plot, success rates, cross-street error CDF) and the numbers to ``--out``.

Each step prints one line with its timing. Archives are reused from ``--out`` on a rerun.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from shadowmatch.core.errors import ShadowMatchError

__all__ = ["DemoError", "register", "run_demo"]

SCHEMES: tuple[str, ...] = ("ss22", "ss23", "ss32", "ss33", "prob", "gn")
SCHEME_LABELS = {"ss22": "SS22", "ss23": "SS23", "ss32": "SS32", "ss33": "SS33", "prob": "prob", "gn": "GN"}
CORRECT_SIDE_M = 5.0
FOOTPATH_M = 2.0


class DemoError(ShadowMatchError):
    """A piece the demo needs is missing or a step failed; the message says which and what to do."""


def register(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="end to end: build archives, serve them, cache with the client, match simulated walks, plot",
        description="Build the synthetic city's archive (and the real TST model's when its data is there), "
        "start the server on 127.0.0.1, cache the region with the client SDK, match simulated walks on both "
        "footpaths of several streets with every scheme, print the paper-style table and write plots.",
    )
    p.add_argument("--out", type=Path, default=Path("shadowmatch-demo"),
                   help="folder for archives, cache, results and plots (default: ./shadowmatch-demo)")
    p.add_argument("--quick", action="store_true", help="a smaller city, fewer walks, no TST model (under a minute)")
    p.add_argument("--no-tst", action="store_true", help="skip the real TST model even if its data is present")
    p.add_argument("--data", type=Path, default=None,
                   help="real data folder (default: $SHADOWMATCH_DATA, else ../shared/data)")
    p.add_argument("--workers", type=int, default=None, help="build processes (default: CPU count)")
    p.add_argument("--rebuild", action="store_true", help="rebuild archives even if --out holds them")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import logging

    if not args.verbose:  # one line per step; the HTTP client's per-request lines only with -v
        for name in ("httpx", "matplotlib", "shadowmatch"):
            logging.getLogger(name).setLevel(logging.WARNING)
    run_demo(out=args.out, quick=args.quick, tst=not args.no_tst, data=args.data, workers=args.workers,
             rebuild=args.rebuild)
    return 0


# --- reporting ---------------------------------------------------------------------------------------


class Steps:
    """One line per step: ``[3/7] caching the region with the client ... 0.4 s  (16 tiles, 116 kB)``."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.n = 0
        self.t0 = time.perf_counter()

    @contextlib.contextmanager
    def step(self, what: str) -> Iterator[list[str]]:
        self.n += 1
        print(f"[{self.n}/{self.total}] {what} ...", end="", flush=True)
        t = time.perf_counter()
        note: list[str] = []
        try:
            yield note
        except BaseException:
            print(f" failed after {time.perf_counter() - t:.1f} s", flush=True)
            raise
        extra = f"  ({'; '.join(note)})" if note else ""
        print(f" {time.perf_counter() - t:.1f} s{extra}", flush=True)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


def need(module: str, what: str, extra: str = "all") -> Any:
    """Import a piece of shadowmatch (or a dependency) or explain what is missing."""
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise DemoError(
            f"the demo needs {what} ({module}), which cannot be imported: {exc}. "
            f"Install everything with: pip install -e '.[{extra}]'"
        ) from exc


def data_dir(explicit: Path | None) -> Path | None:
    """The real-data folder: ``--data``, ``$SHADOWMATCH_DATA``, ``../shared/data`` from the current
    folder or from the repository; None if none exists."""
    cands = [explicit] if explicit else []
    env = os.environ.get("SHADOWMATCH_DATA")
    if env:
        cands.append(Path(env))
    cands.append(Path.cwd().parent / "shared" / "data")
    cands.append(Path(__file__).resolve().parents[3].parent / "shared" / "data")
    for c in cands:
        if c is not None and c.is_dir():
            return c
    return None


def _mb(n: float) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e6 else f"{n / 1e3:.0f} kB"


# --- the server ----------------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    url: str
    proc: subprocess.Popen[bytes]
    log_path: Path

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def start_server(archives: dict[str, Path], log_path: Path, timeout_s: float = 90.0) -> Server:
    """uvicorn serving ``archives`` ({id: path}) on 127.0.0.1 and a free port; waits for /readyz."""
    need("uvicorn", "the server's ASGI runner", "server")
    need("shadowmatch.server.app", "the server", "server")
    import httpx

    port = _free_port()
    env = dict(os.environ)
    env["SHADOWMATCH_ARCHIVES"] = ",".join(f"{k}={v}" for k, v in archives.items())
    env.setdefault("SHADOWMATCH_LOG_FORMAT", "text")
    env.pop("SHADOWMATCH_API_KEYS", None)
    logf = open(log_path, "wb")  # the server process writes to it until stopped
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "shadowmatch.server.app:app_from_env",
         "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"],
        env=env, stdout=logf, stderr=subprocess.STDOUT,
    )
    logf.close()
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            tail = log_path.read_text(errors="replace")[-1500:]
            raise DemoError(f"the server exited with code {proc.returncode}; its log ({log_path}) ends:\n{tail}")
        with contextlib.suppress(httpx.TransportError):
            if httpx.get(f"{url}/readyz", timeout=2.0).status_code == 200:
                return Server(url, proc, log_path)
        time.sleep(0.2)
    proc.kill()
    raise DemoError(f"the server did not become ready on {url} within {timeout_s:.0f} s (log: {log_path})")


# --- metrics ---------------------------------------------------------------------------------------------


@dataclass
class Errors:
    """Per-epoch errors of one method: cross-street (signed) and horizontal [m], and failures."""

    cross_m: list[float] = field(default_factory=list)
    horiz_m: list[float] = field(default_factory=list)
    n_failed: int = 0

    def add(self, cross_m: float, horiz_m: float, failed: bool = False) -> None:
        self.cross_m.append(cross_m)
        self.horiz_m.append(horiz_m)
        self.n_failed += int(failed)

    def summary(self) -> dict[str, float]:
        n = len(self.cross_m)
        if n == 0:
            return {"n": 0}
        ax = [abs(v) for v in self.cross_m]
        return {
            "n": n,
            "cross_mean_abs_m": sum(ax) / n,
            "cross_rms_m": math.sqrt(sum(v * v for v in self.cross_m) / n),
            "correct_side_pct": 100.0 * sum(v <= CORRECT_SIDE_M for v in ax) / n,
            "within_2m_pct": 100.0 * sum(v <= FOOTPATH_M for v in ax) / n,
            "horiz_rms_m": math.sqrt(sum(v * v for v in self.horiz_m) / n),
            "failed": self.n_failed,
        }


def cross_and_horizontal(lat: float, lon: float, truth: Any) -> tuple[float, float]:
    """(cross-street error, horizontal error) [m] of (lat, lon) against a truth row."""
    from shadowmatch.core.geodesy import geodetic_to_enu

    e, n, _ = geodetic_to_enu(lat, lon, 0.0, truth.lat_deg, truth.lon_deg, 0.0)
    th = math.radians(truth.street_azimuth_deg)
    cross = float(e) * math.cos(th) - float(n) * math.sin(th)  # component across the street axis
    return cross, math.hypot(float(e), float(n))


def format_table(rows: dict[str, dict[str, float]], title: str) -> str:
    """The paper-style table: one column per method."""
    names = list(rows)
    lines = [title, ""]
    head = f"{'':28s}" + "".join(f"{n:>10s}" for n in names)
    lines += [head, "-" * len(head)]
    spec = [
        ("cross-street mean |e| [m]", "cross_mean_abs_m", "{:.2f}"),
        ("cross-street RMS [m]", "cross_rms_m", "{:.2f}"),
        (f"correct side (≤{CORRECT_SIDE_M:g} m) [%]", "correct_side_pct", "{:.1f}"),
        (f"footpath (≤{FOOTPATH_M:g} m) [%]", "within_2m_pct", "{:.1f}"),
        ("horizontal RMS [m]", "horiz_rms_m", "{:.2f}"),
        ("no fix (fell back) [n]", "failed", "{:.0f}"),
    ]
    for label, key, fmt in spec:
        vals = "".join(f"{fmt.format(rows[n][key]) if key in rows[n] else '-':>10s}" for n in names)
        lines.append(f"{label:28s}{vals}")
    return "\n".join(lines)


def markdown_table(rows: dict[str, dict[str, float]]) -> str:
    names = list(rows)
    out = ["| metric | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for label, key, fmt in [
        ("cross-street mean abs error [m]", "cross_mean_abs_m", "{:.2f}"),
        ("cross-street RMS [m]", "cross_rms_m", "{:.2f}"),
        (f"correct side (≤{CORRECT_SIDE_M:g} m) [%]", "correct_side_pct", "{:.1f}"),
        (f"footpath (≤{FOOTPATH_M:g} m) [%]", "within_2m_pct", "{:.1f}"),
        ("horizontal RMS [m]", "horiz_rms_m", "{:.2f}"),
        ("no fix [n]", "failed", "{:.0f}"),
    ]:
        out.append(f"| {label} | " + " | ".join(fmt.format(rows[n][key]) if key in rows[n] else "-" for n in names)
                   + " |")
    return "\n".join(out)


# --- the walks -------------------------------------------------------------------------------------------


def pick_streets(streets: list[Any], n: int) -> list[Any]:
    """``n`` streets spread over the range of widths (narrowest and widest included)."""
    by_w = sorted(streets, key=lambda s: s.width_m)
    if n >= len(by_w):
        return by_w
    idx = sorted({round(i * (len(by_w) - 1) / max(1, n - 1)) for i in range(n)})
    return [by_w[i] for i in idx]


def footpath_tracks(streets: list[Any], trim_m: float, step_m: float) -> tuple[list[list[tuple[float, float]]],
                                                                            list[list[float]], list[str]]:
    """Walk tracks (lat, lon) along both footpaths of each street, ``trim_m`` short of each end,
    one position every ``step_m`` [m]; the street axis per position [deg]; a label per track."""
    from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu

    tracks, heads, labels = [], [], []
    for s in streets:
        for side in ("left", "right"):
            (lon0, lat0), (lon1, lat1) = (tuple(float(v) for v in q) for q in s.footpaths_lonlat[side])
            e1, n1, _ = geodetic_to_enu(lat1, lon1, 0.0, lat0, lon0, 0.0)
            length = math.hypot(float(e1), float(n1))
            ue, un = float(e1) / length, float(n1) / length
            pts = []
            for k in range(int((length - 2 * trim_m) / step_m) + 1):
                a = trim_m + k * step_m
                lat, lon, _ = enu_to_geodetic(a * ue, a * un, 0.0, lat0, lon0, 0.0)
                pts.append((float(lat), float(lon)))
            tracks.append(pts)
            heads.append([float(s.axis_az_deg) % 180.0] * len(pts))
            labels.append(f"{s.id}-{side}")
    return tracks, heads, labels


@dataclass(frozen=True)
class StaticTruth:
    """A static truth point [deg] and the street axis there [deg, in [0, 180)]."""

    lat_deg: float
    lon_deg: float
    street_azimuth_deg: float


def read_static_truth(csv_path: Path) -> tuple[float, float]:
    """(lat_deg, lon_deg) of a static ground-truth CSV (GPS TOW, TOW, lat, lon, h): the median row."""
    lats, lons = [], []
    for line in csv_path.read_text().splitlines():
        parts = line.split(",")
        try:
            lats.append(float(parts[2]))
            lons.append(float(parts[3]))
        except (IndexError, ValueError):
            continue
    if not lats:
        raise DemoError(f"{csv_path}: no ground-truth rows (expected GPS TOW, TOW, lat, lon, h)")
    lats.sort()
    lons.sort()
    return lats[len(lats) // 2], lons[len(lons) // 2]


def match_real_tst(client: Any, ddir: Path, every: int, note: list[str]) -> tuple[dict[str, dict[str, float]], int]:
    """Match the real 2020 TST recording (u-blox, RINEX + broadcast navigation, SPP initial fixes) on
    the device against the TST archive; errors against its static ground truth."""
    from shadowmatch.core.obsio import read_observations
    from shadowmatch.core.positioning import street_axis_from_skymask
    from shadowmatch.evaluation.simulate import boundary_at

    d = ddir / "hk_tst" / "static_2020"
    obs = d / "2020_06_03_TST_03.obs"
    navs = [d / f"hksc155c.20{k}" for k in ("n", "g", "l")]
    if not obs.exists():
        raise DemoError(f"{obs} is missing")
    epochs = read_observations([obs], nav=[p for p in navs if p.exists()])
    epochs = [e for e in epochs if e.fix is not None][::every]
    if not epochs:
        raise DemoError(f"{obs}: no epoch with an SPP fix")
    lat, lon = read_static_truth(d / "groundTruth_TST.csv")
    b = boundary_at(client.cache.source("hk-tst"), lat, lon)
    axis = street_axis_from_skymask(b[0]) if b is not None else 0.0
    truth = StaticTruth(lat, lon, axis)
    errs: dict[str, Errors] = {"SPP": Errors()}
    for e in epochs:
        assert e.fix is not None
        errs["SPP"].add(*cross_and_horizontal(e.fix.lat_deg, e.fix.lon_deg, truth))
    # a u-blox in Hong Kong: few signals above 40 dB-Hz, so the weak/strong split is the epoch's median
    cfg = {"radius_m": 30.0, "cn0_threshold_dbhz": "auto"}
    for s in SCHEMES:
        fixes = client.match(epochs, "hk-tst", offline=True, scheme=s, config=cfg)
        er = errs[SCHEME_LABELS[s]] = Errors()
        for e, f in zip(epochs, fixes, strict=True):
            assert e.fix is not None
            lt, ln = (f.lat_deg, f.lon_deg) if f.ok else (e.fix.lat_deg, e.fix.lon_deg)
            er.add(*cross_and_horizontal(lt, ln, truth), failed=not f.ok)
    note.append(f"{len(epochs)} epochs (every {every}th of {obs.name}), street axis {axis:.0f}° from the skymask")
    return {k: v.summary() for k, v in errs.items()}, len(epochs)


# --- plots -----------------------------------------------------------------------------------------------


def make_plots(plots: Path, src: Any, sim: Any, fixes: dict[str, list[Any]], errors: dict[str, Errors],
               summary: dict[str, dict[str, float]], cfg_overrides: dict[str, Any]) -> list[Path]:
    """Score map and sky plot of one epoch, success rates and cross-street error CDF of all."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from shadowmatch.core.geodesy import geodetic_to_enu
    from shadowmatch.core.matching import MatchConfig, score_epoch
    from shadowmatch.evaluation.simulate import boundary_at

    out: list[Path] = []
    # the epoch whose SS33 fix gained most across the street over the conventional fix
    gains = [abs(c) - abs(s) for c, s in zip(errors["conventional"].cross_m, errors["SS33"].cross_m, strict=True)]
    k = int(np.argmax(gains)) if gains else 0
    ep, tr = sim.epochs[k], sim.truth[k]
    es = score_epoch(ep, src, MatchConfig(scheme="ss33", **cfg_overrides))
    o_lat, o_lon = es.origin_lat_deg, es.origin_lon_deg

    def en(lat: float, lon: float) -> tuple[float, float]:
        e, n, _ = geodetic_to_enu(lat, lon, 0.0, o_lat, o_lon, 0.0)
        return float(e), float(n)

    fig, ax = plt.subplots(figsize=(7, 6))
    sc = ax.scatter(es.cands.east_m, es.cands.north_m, c=es.score, s=4, cmap="viridis", marker="s", linewidths=0)
    fig.colorbar(sc, ax=ax, label="SS33 score")
    te, tn = en(tr.lat_deg, tr.lon_deg)
    ax.plot(te, tn, "r*", ms=16, label="truth")
    ax.plot(0, 0, "wo", mec="k", ms=9, label="conventional fix (search centre)")
    f = fixes["ss33"][k]
    if f.ok:
        fe, fn = en(f.lat_deg, f.lon_deg)
        ax.plot(fe, fn, "mX", ms=12, mec="k", label="SS33 fix")
    ax.set_aspect("equal")
    ax.set_xlabel("east of the search centre [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"score map, {ep.source}, {ep.utc:%H:%M:%S} UTC (indoor points are blank)")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8)
    out.append(plots / "score_map.png")
    fig.savefig(out[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    # sky plot at the truth: the building boundary and the satellites
    b = boundary_at(src, tr.lat_deg, tr.lon_deg)
    fig = plt.figure(figsize=(6.5, 6.5))
    pax: Any = fig.add_subplot(projection="polar")
    pax.set_theta_zero_location("N")
    pax.set_theta_direction(-1)
    if b is not None:
        n_az = len(b[0])
        th = np.radians((np.arange(n_az + 1) + 0.5) * 360.0 / n_az)
        r_b = 90.0 - np.append(b[0], b[0][0])
        pax.fill_between(th, r_b, 90.0, color="0.6", alpha=0.6, label="buildings")
    a = ep.arrays()
    r = 90.0 - a["el_deg"]
    tracked = a["tracked"]
    cn0 = np.where(np.isfinite(a["cn0_dbhz"]), a["cn0_dbhz"], 0.0)
    s1 = pax.scatter(np.radians(a["az_deg"][tracked]), r[tracked], c=cn0[tracked], cmap="plasma", s=60,
                    edgecolors="k", vmin=25, vmax=50, label="tracked")
    pax.scatter(np.radians(a["az_deg"][~tracked]), r[~tracked], marker="x", c="k", s=40, label="not tracked")
    fig.colorbar(s1, ax=pax, label="C/N0 [dB-Hz]", shrink=0.7, pad=0.1)
    pax.set_rlim(0, 90)
    pax.set_yticks([0, 30, 60, 90])
    pax.set_yticklabels(["90°", "60°", "30°", "0°"])
    pax.set_rlabel_position(112.5)
    pax.set_title(f"sky at the truth ({tr.lat_deg:.6f}, {tr.lon_deg:.6f})", pad=18)
    pax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.12), fontsize=8)
    out.append(plots / "sky_plot.png")
    fig.savefig(out[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    # success rates
    names = list(summary)
    x = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(8, 4.5))
    side = [summary[n].get("correct_side_pct", 0.0) for n in names]
    foot = [summary[n].get("within_2m_pct", 0.0) for n in names]
    ax.bar(x - 0.2, side, 0.4, label=f"correct side of the street (≤{CORRECT_SIDE_M:g} m)")
    ax.bar(x + 0.2, foot, 0.4, label=f"footpath vs lane (≤{FOOTPATH_M:g} m)")
    for i, (v1, v2) in enumerate(zip(side, foot, strict=True)):
        ax.text(i - 0.2, v1 + 1, f"{v1:.0f}", ha="center", fontsize=8)
        ax.text(i + 0.2, v2 + 1, f"{v2:.0f}", ha="center", fontsize=8)
    ax.set_xticks(x, names)
    ax.set_ylim(0, 105)
    ax.set_ylabel("epochs [%]")
    ax.set_title("cross-street success rates, simulated walks on both footpaths")
    ax.legend(fontsize=8, loc="lower right")
    out.append(plots / "success_rates.png")
    fig.savefig(out[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)

    # cross-street error CDF
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for n in names:
        v = np.sort(np.abs(errors[n].cross_m))
        if len(v):
            ax.step(v, np.arange(1, len(v) + 1) / len(v) * 100, where="post", label=n,
                    lw=2.5 if n in ("conventional", "SS33") else 1.2)
    ax.axvline(CORRECT_SIDE_M, color="0.5", ls=":")
    ax.axvline(FOOTPATH_M, color="0.5", ls="--")
    ax.set_xlim(0, 25)
    ax.set_xlabel("cross-street error [m]")
    ax.set_ylabel("epochs [%]")
    ax.legend(fontsize=8)
    ax.set_title("cross-street error, cumulative")
    out.append(plots / "cross_street_cdf.png")
    fig.savefig(out[-1], dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


# --- the demo ----------------------------------------------------------------------------------------------


def _build(model: Any, path: Path, name: str, workers: int | None, rebuild: bool, note: list[str]) -> Path:
    from shadowmatch.core.archive import ArchiveReader

    if path.exists() and not rebuild:
        try:
            with ArchiveReader(path) as r:
                note.append(f"reused {path.name}: {len(r)} tiles, {_mb(path.stat().st_size)}")
            return path
        except ShadowMatchError:
            path.unlink()
    build = need("shadowmatch.worker.build", "the worker's archive builder", "worker")
    rep = build.build_archive(model, path, workers=workers, progress=False, name=name)
    note.append(f"{rep.n_tiles} tiles, {rep.n_outdoor:,} outdoor points, {_mb(rep.archive_bytes)}, "
                f"{rep.bytes_per_boundary:.0f} B per boundary")
    return path


def run_demo(*, out: Path, quick: bool = False, tst: bool = True, data: Path | None = None,
             workers: int | None = None, rebuild: bool = False) -> dict[str, Any]:
    """Run the demo; returns the results (also written to ``out/results.json``)."""
    t_start = time.perf_counter()
    out = out.resolve()
    for sub in ("archives", "plots"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    ddir = data_dir(data) if (tst and not quick) else None
    tst_kml = ddir / "hk_tst" / "model" / "demo_HK_TST_fix.kml" if ddir else None
    do_tst = bool(tst_kml and tst_kml.exists())
    steps = Steps(7 + 2 * int(do_tst))
    print(f"shadowmatch demo → {out}" + ("  (quick)" if quick else ""))
    if not do_tst and tst and not quick:
        print("    (the real TST model is not here: set SHADOWMATCH_DATA to the data folder to include it)")

    # pieces first, so a missing one is reported before any work
    synthetic = need("shadowmatch.worker.synthetic", "the synthetic city", "worker")
    need("shadowmatch.worker.build", "the worker's archive builder", "worker")
    simulate = need("shadowmatch.evaluation.simulate", "the simulator", "all")
    need("shadowmatch.core.matching", "the shared core's matching", "all")
    need("matplotlib", "matplotlib for the plots", "plot")
    need("uvicorn", "the server's ASGI runner", "server")
    from shadowmatch.client import Client

    size_m = 250.0 if quick else 400.0
    with steps.step(f"building the synthetic city's archive ({size_m:.0f} m × {size_m:.0f} m, 1 m grid)") as note:
        city = synthetic.synthetic_city(seed=0, size_m=size_m)
        syn_path = _build(city.model, out / "archives" / f"synthetic-{size_m:.0f}.pmtiles", "synthetic",
                          workers, rebuild, note)
    archives = {"synthetic": syn_path}
    if do_tst:
        with steps.step("building the Tsim Sha Tsui archive (39 LoD1 blocks, KML)") as note:
            loaders = need("shadowmatch.worker.loaders", "the worker's model loaders", "worker")
            assert tst_kml is not None
            tst_path = out / "archives" / "hk-tst.pmtiles"
            model = None if (tst_path.exists() and not rebuild) else loaders.load_model([tst_kml])
            archives["hk-tst"] = _build(model, tst_path, "hk-tst", workers, rebuild, note)

    server: Server | None = None
    stack = contextlib.ExitStack()
    try:
        with steps.step("starting the server (uvicorn on 127.0.0.1)") as note:
            server = start_server(archives, out / "server.log")
            note.append(f"{server.url}, datasets: {', '.join(archives)}")

        client = stack.enter_context(Client(server.url, cache_dir=out / "cache"))
        with steps.step("caching the regions with the client SDK") as note:
            for ds in archives:
                info = client.dataset(ds)
                r = client.download_region(ds, info["bounds"], progress=False)
                note.append(f"{ds}: {r.n_tiles} tiles, {_mb(r.total_bytes)}, fetched {r.n_fetched}"
                            f" ({_mb(r.bytes_fetched)}), {r.n_skipped} already cached")
            again = client.download_region("synthetic", client.dataset("synthetic")["bounds"], progress=False)
            note.append(f"rerun fetched {again.n_fetched}")

        src = client.cache.source("synthetic")
        n_streets = 2 if quick else 4
        step_m = 10.0 if quick else 7.0
        with steps.step(f"simulating walks on both footpaths of {n_streets} streets") as note:
            streets = pick_streets(city.streets, n_streets)
            tracks, heads, labels = footpath_tracks(streets, trim_m=30.0, step_m=step_m)
            params = simulate.SimParams()
            sim = simulate.SimResult()
            t0 = datetime(2024, 5, 1, 2, 0, tzinfo=UTC)
            for i, (trk, hd, lab) in enumerate(zip(tracks, heads, labels, strict=True)):
                one = simulate.simulate(src, [trk], t0 + timedelta(minutes=17 * i), interval_s=step_m / 1.4, params=params, seed=i,
                                        headings_deg=[hd])
                for e in one.epochs:
                    e.source = lab
                sim.epochs += one.epochs
                sim.truth += one.truth
            if not sim.epochs:
                raise DemoError("the simulator produced no epochs (all walk points indoors?)")
            n_sat = sum(len(e.satellites) for e in sim.epochs) / len(sim.epochs)
            note.append(f"{len(tracks)} walks, {len(sim.epochs)} epochs, "
                        f"{n_sat:.0f} satellites per epoch; streets "
                        + ", ".join(f"{s.id} {s.width_m:.0f} m" for s in streets))

        cfg = {"radius_m": 30.0}
        fixes: dict[str, list[Any]] = {}
        with steps.step(f"matching {len(sim.epochs)} epochs on the device with {len(SCHEMES)} schemes") as note:
            times = []
            for s in SCHEMES:
                t = time.perf_counter()
                res = client.match(sim.epochs, "synthetic", offline=True, scheme=s, config=cfg)
                fixes[s] = res if isinstance(res, list) else [res]
                times.append((time.perf_counter() - t) / len(sim.epochs) * 1000)
            note.append(", ".join(f"{SCHEME_LABELS[s]} {ms:.1f} ms" for s, ms in zip(SCHEMES, times, strict=True))
                        + " per epoch")

        with steps.step("checking the server's /v1/match gives the same fixes") as note:
            k = min(5, len(sim.epochs))
            remote = client.match_remote(sim.epochs[:k], "synthetic", scheme="ss33", config=cfg)
            assert isinstance(remote, list)
            same = sum(
                1 for a, b in zip(fixes["ss33"][:k], remote, strict=True)
                if a.ok == b.ok and (not a.ok or (abs(a.lat_deg - b.lat_deg) < 1e-9 and abs(a.lon_deg - b.lon_deg) < 1e-9))
            )
            note.append(f"{same}/{k} identical")
            if same != k:
                raise DemoError(f"the device and the server disagree on {k - same} of {k} fixes")

        real: dict[str, dict[str, float]] | None = None
        n_real = 0
        if do_tst and ddir is not None:
            with steps.step("matching the real TST recording (u-blox, 2020) on the device") as note:
                try:
                    real, n_real = match_real_tst(client, ddir, every=4, note=note)
                except (ShadowMatchError, ImportError, OSError) as exc:
                    note.append(f"skipped: {exc}")
    except BaseException:
        stack.close()
        raise
    finally:
        if server is not None:
            server.stop()

    errors: dict[str, Errors] = {"conventional": Errors()}
    for s in SCHEMES:
        errors[SCHEME_LABELS[s]] = Errors()
    with steps.step("scoring against the truth and writing plots") as note:
        rows_csv = ["epoch,source,utc,truth_lat_deg,truth_lon_deg,method,lat_deg,lon_deg,ok,cross_m,horiz_m"]
        for i, (ep, tr) in enumerate(zip(sim.epochs, sim.truth, strict=True)):
            assert ep.fix is not None
            c0, h0 = cross_and_horizontal(ep.fix.lat_deg, ep.fix.lon_deg, tr)
            errors["conventional"].add(c0, h0)
            rows_csv.append(f"{i},{ep.source},{ep.utc.isoformat()},{tr.lat_deg:.8f},{tr.lon_deg:.8f},conventional,"
                            f"{ep.fix.lat_deg:.8f},{ep.fix.lon_deg:.8f},1,{c0:.3f},{h0:.3f}")
            for s in SCHEMES:
                f = fixes[s][i]
                lat, lon = (f.lat_deg, f.lon_deg) if f.ok else (ep.fix.lat_deg, ep.fix.lon_deg)
                c, h = cross_and_horizontal(lat, lon, tr)
                errors[SCHEME_LABELS[s]].add(c, h, failed=not f.ok)
                rows_csv.append(f"{i},{ep.source},{ep.utc.isoformat()},{tr.lat_deg:.8f},{tr.lon_deg:.8f},{s},"
                                f"{lat:.8f},{lon:.8f},{int(f.ok)},{c:.3f},{h:.3f}")
        summary = {name: e.summary() for name, e in errors.items()}
        (out / "fixes.csv").write_text("\n".join(rows_csv) + "\n")
        plots = make_plots(out / "plots", src, sim, fixes, errors, summary, cfg)
        note.append(f"{len(plots)} plots")
    stack.close()

    title = (f"Shadow matching on simulated walks: synthetic city, {len(sim.epochs)} epochs on both footpaths of "
             f"{len(streets)} streets (widths {', '.join(f'{s.width_m:.0f}' for s in streets)} m), "
             f"search radius {cfg['radius_m']:.0f} m about the conventional fix")
    table = format_table(summary, title)
    print()
    print(table)
    print()
    print("Paper (Wang, Groves & Ziebart 2013, 22 London sites, survey receivers, 20 m circle about the truth): "
          "SS33 cross-street mean 1.61 m, RMS 2.86 m, correct side 89.3 %, ≤ 2 m 63.6 %.")
    if real is not None:
        print()
        print(format_table(real, f"Real data: the 2020 Tsim Sha Tsui static recording (u-blox), {n_real} epochs, "
                                 "SPP initial fixes, 30 m radius; cross-street along the skymask's street axis"))
    results = {
        "out": str(out),
        "archives": {k: str(v) for k, v in archives.items()},
        "n_epochs": len(sim.epochs),
        "streets": [{"id": s.id, "width_m": s.width_m, "axis_az_deg": s.axis_az_deg} for s in streets],
        "config": cfg,
        "summary": summary,
        "real_tst": real,
        "plots": [str(p) for p in plots],
        "elapsed_s": time.perf_counter() - t_start,
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    md = f"{title}\n\n{markdown_table(summary)}\n"
    if real is not None:
        md += f"\nReal data, TST 2020 static recording, {n_real} epochs:\n\n{markdown_table(real)}\n"
    (out / "table.md").write_text(md)
    print()
    print(f"done in {results['elapsed_s']:.0f} s. Plots: {out / 'plots'}  "
          f"(score_map.png, sky_plot.png, success_rates.png, cross_street_cdf.png); "
          f"numbers: {out / 'results.json'}, {out / 'table.md'}, {out / 'fixes.csv'}")
    return results
