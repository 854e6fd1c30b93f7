"""``shadowmatch demo [--out DIR] [--quick]``: the whole system end to end, in one command.

1. build the synthetic city's skymask archive with the worker (and the real Tsim Sha Tsui model's,
   when ``../shared/data`` or ``$SHADOWMATCH_DATA`` is there);
2. start the server (a real uvicorn process on 127.0.0.1, a free port);
3. cache the city's region with the client SDK (resumable, verified);
4. simulate walks along both footpaths of several streets (``shadowmatch.evaluation.simulation``);
5. match every epoch on the device, with every scoring scheme, through the SDK (offline);
   check a few against the server's ``/v1/match``;
6. score the fixes against the truth, print the paper-style table (schemes side by side vs. the
   conventional fix) and write plots (score map, sky plot, success rates, cross-street error CDF),
   the fixes and truth as CSV, and the numbers to ``--out``.

Metrics, table, CSVs and plots are the evaluation toolkit's (:mod:`shadowmatch.evaluation.metrics`,
``tables``, ``plots``, ``simulate``), so ``shadowmatch evaluate --truth OUT/truth.csv --est
OUT/fixes_*.csv`` reproduces the demo's numbers (without ``fallback``). An epoch without a
shadow-matching fix counts with its conventional fix, as a device would report it; the table's
caption says so and its "fell back" row says how many.

Each step prints one line with its timing. Archives are reused from ``--out`` on a rerun.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any

from shadowmatch.core.errors import ShadowMatchError
from shadowmatch.core.match.schemes import SCHEMES as _SCHEME_REGISTRY
from shadowmatch.core.sizes import mb
from shadowmatch.worker.loaders.cli import add_model_arguments, model_options
from shadowmatch.worker.loaders.options import ModelOptions

_REGISTERED: tuple[str, ...] = tuple(_SCHEME_REGISTRY)

__all__ = ["DemoError", "register", "run_demo"]

# Methods: a scoring scheme, alone (single epoch) or "+FILTER" (filtered over time, per walk).
SCHEMES: tuple[str, ...] = (*_REGISTERED, "prob+grid", "prob+particle", "prob+smoother")
"""Every registered scheme on single epochs, the causal filters and the default batch matching (the smoother)."""
SCHEME_LABELS = {**{s: s.upper() if s.startswith("ss") or s == "gn" else s for s in _REGISTERED},
                 "prob+grid": "prob+grid", "prob+particle": "prob+PF", "prob+smoother": "prob+smoother"}
RADIUS_M = 30.0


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
    p.add_argument("--json", action="store_true",
                   help="print the results (results.json) on stdout; the step lines and tables go to stderr")
    p.add_argument("--serve", action="store_true",
                   help="at the end, keep serving the archives (the viewer at the printed URL) until Ctrl-C")
    p.add_argument("--port", type=int, default=None, help="with --serve: the port (default: a free one)")
    add_model_arguments(p, title="options for reading the real TST model (its KML needs none)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    # one line per step; the HTTP client's per-request lines only with -v (the levels are put back after, so
    # that a process which runs the demo, a test session say, keeps its own logging)
    quieted = [] if args.verbose else [logging.getLogger(n) for n in ("httpx", "matplotlib", "shadowmatch")]
    before = [lg.level for lg in quieted]
    for lg in quieted:
        lg.setLevel(logging.WARNING)
    stream = None if args.quiet else (sys.stderr if args.json else sys.stdout)
    try:
        results = run_demo(out=args.out, quick=args.quick, tst=not args.no_tst, data=args.data,
                           workers=args.workers, rebuild=args.rebuild, stream=stream, model_options=model_options(args))
        if args.serve:
            serve_until_interrupted(results, stream or sys.stderr, port=args.port)
    finally:
        for lg, level in zip(quieted, before, strict=True):
            lg.setLevel(level)
    if args.json:
        print(json.dumps(results, default=str))
    return 0


# --- reporting ---------------------------------------------------------------------------------------


class Steps:
    """One line per step: ``[3/7] caching the region with the client ... 0.4 s  (16 tiles, 116 kB)``."""

    def __init__(self, total: int, stream: IO[str] | None = None) -> None:
        self.total = total
        self.n = 0
        self.t0 = time.perf_counter()
        self.stream = stream  # None: silent (-q)

    def print(self, *parts: Any, end: str = "\n") -> None:
        if self.stream is not None:
            print(*parts, end=end, file=self.stream, flush=True)

    @contextlib.contextmanager
    def step(self, what: str) -> Iterator[list[str]]:
        self.n += 1
        self.print(f"[{self.n}/{self.total}] {what} ...", end="")
        t = time.perf_counter()
        note: list[str] = []
        try:
            yield note
        except BaseException:
            self.print(f" failed after {time.perf_counter() - t:.1f} s")
            raise
        extra = f"  ({'; '.join(note)})" if note else ""
        self.print(f" {time.perf_counter() - t:.1f} s{extra}")

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


def data_dir(explicit: Path | None) -> Path | None:
    """The real-data folder: ``--data``, ``$SHADOWMATCH_DATA``, ``../shared/data`` from the current
    folder or from the repository; None if none exists."""
    from shadowmatch.tools.datapaths import find_shared_data

    return find_shared_data(explicit)


# --- the server ----------------------------------------------------------------------------------------


def viewer_url(server_url: str, dataset: str) -> str:
    """The viewer's page showing ``dataset`` (docs/viewer.md: ``?dataset=ID`` fits the map to it)."""
    return f"{server_url}/?dataset={dataset}"


def serve_until_interrupted(results: dict[str, Any], stream: IO[str], port: int | None = None) -> None:
    """``--serve``: serve the demo's archives again until Ctrl-C (or SIGTERM), printing the viewer's URL."""
    import signal

    archives = {k: Path(v) for k, v in results["archives"].items()}
    server = start_server(archives, Path(results["out"]) / "server.log", port=port)
    stop = {"now": False}

    def _stop(*_: Any) -> None:
        stop["now"] = True

    old = signal.signal(signal.SIGTERM, _stop)
    try:
        print(f"serving {', '.join(archives)} at {server.url}: the viewer at {viewer_url(server.url, 'synthetic')}, "
              f"the API docs at {server.url}/docs; Ctrl-C stops", file=stream, flush=True)
        while not stop["now"] and server.proc.poll() is None:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        signal.signal(signal.SIGTERM, old)
        server.stop()
    print("server stopped", file=stream, flush=True)


def start_server(archives: dict[str, Path], log_path: Path, timeout_s: float = 90.0, port: int | None = None) -> Any:
    """``shadowmatch serve`` of ``archives`` ({id: path}) on 127.0.0.1 and a free port, without API keys,
    logging to ``log_path``; waits for /readyz. Returns a :class:`shadowmatch.server.launch.ServerProcess`
    (``.url``, ``.stop()``)."""
    from shadowmatch.server.launch import ServerStartError
    from shadowmatch.server.launch import start_server as launch

    env = dict(os.environ)
    env.setdefault("SHADOWMATCH_LOG_FORMAT", "text")
    env.pop("SHADOWMATCH_API_KEYS", None)
    try:
        # a --port given last wins over the free one the launcher picks
        return launch(archives, env=env, log_path=log_path, timeout_s=timeout_s,
                      serve_args=["--port", str(port)] if port is not None else ())
    except ServerStartError as exc:
        raise DemoError(f"the demo's server did not start: {exc}") from None


# --- the walks and the real recording ----------------------------------------------------------------


def pick_streets(streets: list[Any], n: int) -> list[Any]:
    """``n`` streets spread over the range of widths (narrowest and widest included)."""
    by_w = sorted(streets, key=lambda s: s.width_m)
    if n >= len(by_w):
        return by_w
    idx = sorted({round(i * (len(by_w) - 1) / max(1, n - 1)) for i in range(n)})
    return [by_w[i] for i in idx]


def match_all(client: Any, epochs: list[Any], dataset: str, cfg: dict[str, Any]) -> tuple[dict[str, list[Any]],
                                                                                          dict[str, float]]:
    """Every scheme's fixes of ``epochs`` on the device (offline) and its time per epoch [ms]."""
    fixes: dict[str, list[Any]] = {}
    ms: dict[str, float] = {}
    for s in SCHEMES:
        scheme, _, filt = s.partition("+")
        t = time.perf_counter()
        res = client.match(epochs, dataset, offline=True, scheme=scheme, filter=filt or "none", config=cfg)
        fixes[s] = res if isinstance(res, list) else [res]
        ms[s] = (time.perf_counter() - t) / max(1, len(epochs)) * 1000.0
    return fixes, ms


def score(truth: Any, fixes: dict[str, list[Any]], ms: dict[str, float], conventional: str, **kw: Any) -> tuple[
        dict[str, Any], dict[str, dict[str, Any]]]:
    """The toolkit's errors ({label: ErrorSet}) and statistics of every scheme and the conventional
    fix, epochs without a fix counted with their conventional fix; ``kw`` go to ``compare``."""
    from shadowmatch.evaluation.metrics import compare, error_stats
    from shadowmatch.evaluation.tables import fix_table

    errors = compare(truth, {SCHEME_LABELS[s]: fix_table(f) for s, f in fixes.items()}, fallback=True,
                     conventional=conventional, **kw)
    stats = {lab: error_stats(es) for lab, es in errors.items()}
    for s, v in ms.items():
        stats[SCHEME_LABELS[s]]["ms_per_epoch"] = v
    return errors, stats


def match_real_tst(client: Any, ddir: Path, every: int, note: list[str]) -> tuple[dict[str, dict[str, Any]], int]:
    """Match the real 2020 TST recording (u-blox, RINEX + broadcast navigation, SPP initial fixes) on
    the device against the TST archive; errors against its static ground truth, across the street
    axis of the skymask at the truth."""
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.evaluation.tables import read_truth_csv

    d = ddir / "hk_tst" / "static_2020"
    obs = d / "2020_06_03_TST_03.obs"
    navs = [d / f"hksc155c.20{k}" for k in ("n", "g", "l")]
    if not obs.exists():
        raise DemoError(f"{obs} is missing")
    epochs = read_observations([obs], nav=[p for p in navs if p.exists()])
    epochs = [e for e in epochs if e.fix is not None][::every]
    if not epochs:
        raise DemoError(f"{obs}: no epoch with an SPP fix")
    truth = read_truth_csv(d / "groundTruth_TST.csv")
    # a u-blox in Hong Kong: few signals above 40 dB-Hz, so the weak/strong split is the epoch's median
    fixes, ms = match_all(client, epochs, "hk-tst", {"radius_m": RADIUS_M, "cn0_threshold_dbhz": "auto"})
    errors, stats = score(truth, fixes, ms, "SPP", static=True, street="skymask", tiles=client.cache.source("hk-tst"))
    import numpy as np

    has_axis = bool(np.isfinite(errors["SPP"].cross_m).any())  # all NaN if the skymask gave no street axis
    note.append(f"{len(epochs)} epochs (every {every}th of {obs.name}), street axis from the skymask at the truth"
                + ("" if has_axis else ": none there, no cross-street figures"))
    return stats, len(epochs)


# --- plots -----------------------------------------------------------------------------------------------


def make_plots(plots: Path, src: Any, sim: Any, fixes: dict[str, list[Any]], errors: dict[str, Any],
               stats: dict[str, dict[str, Any]], cfg: dict[str, Any]) -> list[Path]:
    """The toolkit's plots: score map and sky plot of the epoch where SS33 gained most across the
    street over the conventional fix; success rates and the cross-street error CDF of all epochs."""
    import numpy as np

    from shadowmatch.core.match.matching import MatchConfig, score_epoch
    from shadowmatch.evaluation.plots import (
        plot_cross_cdf,
        plot_epoch_skyplot,
        plot_score_map,
        plot_success_bars,
    )
    from shadowmatch.evaluation.simulation import boundary_at

    gain = np.abs(errors["conventional"].cross_m) - np.abs(errors["SS33"].cross_m)
    k = int(np.nanargmax(gain)) if np.isfinite(gain).any() else 0
    ep, tr = sim.epochs[k], sim.truth[k]
    es = score_epoch(ep, src, MatchConfig(scheme="ss33", **cfg))
    out = [plots / "score_map.png"]
    plot_score_map(es, out[-1], truth_latlon=(tr.lat_deg, tr.lon_deg), fix=fixes["ss33"][k],
                   title=f"SS33 scores, {ep.source}, {ep.utc:%H:%M:%S} UTC (indoor points blank)")
    b = boundary_at(src, tr.lat_deg, tr.lon_deg)
    if b is not None:
        out.append(plots / "sky_plot.png")
        plot_epoch_skyplot(ep, b[0], out[-1], threshold_dbhz=es.threshold_dbhz,
                           title=f"sky at the truth, {ep.source}, {ep.utc:%H:%M:%S} UTC")
    out.append(plots / "success_rates.png")
    plot_success_bars(stats, out[-1], title="cross-street success rates, simulated walks on both footpaths")
    out.append(plots / "cross_street_cdf.png")
    plot_cross_cdf(errors, out[-1], bold=("conventional", "SS33"))
    return out


# --- the demo ----------------------------------------------------------------------------------------------


def _build(model: Any, path: Path, name: str, workers: int | None, rebuild: bool, note: list[str]) -> Path:
    from shadowmatch.core.tiles.archive import ArchiveReader

    if path.exists() and not rebuild:
        try:
            with ArchiveReader(path) as r:
                note.append(f"reused {path.name}: {len(r)} tiles, {mb(path.stat().st_size)}")
            return path
        except ShadowMatchError:
            path.unlink()
    from shadowmatch.worker.build import build_archive

    rep = build_archive(model, path, workers=workers, progress=False, name=name)
    note.append(f"{rep.n_tiles} tiles, {rep.n_outdoor:,} outdoor points, {mb(rep.archive_bytes)}, "
                f"{rep.bytes_per_boundary:.0f} B per boundary")
    return path


def run_demo(*, out: Path, quick: bool = False, tst: bool = True, data: Path | None = None,
             workers: int | None = None, rebuild: bool = False, stream: IO[str] | None = sys.stdout,
             model_options: ModelOptions | None = None) -> dict[str, Any]:
    """Run the demo; returns the results (also written to ``out/results.json``). The step lines and tables go
    to ``stream`` (None: nothing). ``model_options``: how to read the real TST model (default: the defaults)."""
    t_start = time.perf_counter()
    out = out.resolve()
    ddir = data_dir(data) if (tst and not quick) else None
    tst_kml = ddir / "hk_tst" / "model" / "demo_HK_TST_fix.kml" if ddir else None
    do_tst = bool(tst_kml and tst_kml.exists())

    from shadowmatch.client import Client
    from shadowmatch.evaluation.simulation import simulate, synthetic_footpath_walks
    from shadowmatch.evaluation.tables import results_table, truth_from_rows, write_fixes_csv, write_truth_csv
    from shadowmatch.worker.synthetic import synthetic_city

    for sub in ("archives", "plots"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    steps = Steps(7 + 2 * int(do_tst), stream)
    say = steps.print  # every line of the demo goes to the chosen stream
    say(f"shadowmatch demo → {out}" + ("  (quick)" if quick else ""))
    if not do_tst and tst and not quick:
        say("    (the real TST model is not here: set SHADOWMATCH_DATA to the data folder to include it)")

    size_m = 250.0 if quick else 400.0
    with steps.step(f"building the synthetic city's archive ({size_m:.0f} m × {size_m:.0f} m, 1 m grid)") as note:
        city = synthetic_city(seed=0, size_m=size_m)
        syn_path = _build(city.model, out / "archives" / f"synthetic-{size_m:.0f}.pmtiles", "synthetic",
                          workers, rebuild, note)
    archives = {"synthetic": syn_path}
    if do_tst:
        with steps.step("building the Tsim Sha Tsui archive (39 LoD1 blocks, KML)") as note:
            from shadowmatch.worker.loaders.loading import load_model

            assert tst_kml is not None
            tst_path = out / "archives" / "hk-tst.pmtiles"
            model = None if (tst_path.exists() and not rebuild) else load_model([tst_kml], model_options)
            archives["hk-tst"] = _build(model, tst_path, "hk-tst", workers, rebuild, note)

    server: Any = None
    stack = contextlib.ExitStack()
    cfg = {"radius_m": RADIUS_M}
    try:
        with steps.step("starting the server (uvicorn on 127.0.0.1)") as note:
            server = start_server(archives, out / "server.log")
            note.append(f"{server.url}, datasets: {', '.join(archives)}; viewer at {viewer_url(server.url, 'synthetic')}"
                        " while the demo runs (--serve keeps it)")

        client = stack.enter_context(Client(server.url, cache_dir=out / "cache"))
        with steps.step("caching the regions with the client SDK") as note:
            for ds in archives:
                info = client.dataset(ds)
                r = client.download_region(ds, info["bounds"], progress=False)
                note.append(f"{ds}: {r.n_tiles} tiles, {mb(r.total_bytes)}, fetched {r.n_fetched}"
                            f" ({mb(r.bytes_fetched)}), {r.n_skipped} already cached")
            again = client.download_region("synthetic", client.dataset("synthetic")["bounds"], progress=False)
            note.append(f"rerun fetched {again.n_fetched}")

        src = client.cache.source("synthetic")
        n_streets = 2 if quick else 4
        step_m = 10.0 if quick else 7.0
        with steps.step(f"simulating walks on both footpaths of {n_streets} streets") as note:
            streets = pick_streets(city.streets, n_streets)
            tracks, axes, labels = synthetic_footpath_walks(streets, speed_mps=1.4, interval_s=step_m / 1.4,
                                                                     trim_m=30.0)
            sim = simulate(src, tracks, datetime(2024, 5, 1, 2, 0, tzinfo=UTC), interval_s=step_m / 1.4,
                                    seed=0, headings_deg=axes, track_gap_s=600.0,
                                    sides=[-1 if lab.endswith("-left") else 1 for lab in labels])
            if not sim.epochs:
                raise DemoError("the simulator produced no epochs (all walk points indoors?)")
            for e, tr in zip(sim.epochs, sim.truth, strict=True):
                e.source = labels[tr.site]
            n_sat = sum(len(e.satellites) for e in sim.epochs) / len(sim.epochs)
            note.append(f"{len(tracks)} walks, {len(sim.epochs)} epochs, {n_sat:.0f} satellites per epoch; streets "
                        + ", ".join(f"{s.id} {s.width_m:.0f} m" for s in streets))

        with steps.step(f"matching {len(sim.epochs)} epochs on the device with {len(SCHEMES)} methods") as note:
            fixes, ms = match_all(client, sim.epochs, "synthetic", cfg)
            note.append(", ".join(f"{SCHEME_LABELS[s]} {v:.1f} ms" for s, v in ms.items()) + " per epoch")

        with steps.step("checking the server's /v1/match gives the same fixes") as note:
            k = min(5, len(sim.epochs))
            remote = client.match_remote(sim.epochs[:k], "synthetic", scheme="ss33", filter="none", config=cfg)
            device = client.match(sim.epochs[:k], "synthetic", offline=True, scheme="ss33", filter="none", config=cfg)
            assert isinstance(remote, list) and isinstance(device, list)
            same = sum(
                1 for a, b in zip(device, remote, strict=True)
                if a.ok == b.ok and (not a.ok or (abs(a.lat_deg - b.lat_deg) < 1e-9 and abs(a.lon_deg - b.lon_deg) < 1e-9))
            )
            note.append(f"{same}/{k} identical")
            if same != k:
                raise DemoError(f"the device and the server disagree on {k - same} of {k} fixes")

        real: dict[str, dict[str, Any]] | None = None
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

    with steps.step("scoring against the truth and writing plots") as note:
        truth = truth_from_rows(sim.truth)
        errors, summary = score(truth, fixes, ms, "conventional", street="truth")
        write_truth_csv(sim.truth, out / "truth.csv")
        csvs = [out / f"fixes_{s.replace('+', '_')}.csv" for s in SCHEMES]
        for s, path in zip(SCHEMES, csvs, strict=True):
            write_fixes_csv(fixes[s], path)
        plots = make_plots(out / "plots", src, sim, fixes, errors, summary, cfg)
        note.append(f"{len(plots)} plots")
    stack.close()

    caption = (f"Shadow matching on simulated walks: synthetic city, {len(sim.epochs)} epochs on both footpaths of "
               f"{len(streets)} streets (widths {', '.join(f'{s.width_m:.0f}' for s in streets)} m), "
               f"search radius {RADIUS_M:.0f} m about the conventional fix; cross-street across each street's axis.")
    paper = ("Paper (Wang, Groves & Ziebart 2013, 22 London sites, survey receivers, 20 m circle about the truth): "
             "SS33 cross-street mean 1.61 m, RMS 2.86 m, correct side 89.3 %, ≤ 2 m 63.6 %.")
    if "prob+smoother" in summary:
        caption += " The default of `shadowmatch match` is prob+smoother (the prob scheme, smoothed over each walk)."
    gn, conv = summary.get("GN"), summary.get("conventional")
    gn_rms = ((gn or {}).get("cross") or {}).get("rms_m")
    conv_rms = ((conv or {}).get("cross") or {}).get("rms_m")
    if gn_rms is not None and conv_rms is not None and gn_rms > conv_rms:
        caption += (" GN (Gauss–Newton on the smoothed boundary) does worse than the conventional fix here: it "
                    "starts at that fix and stops in local minima, as Ng et al. (2021) report for it too.")
    real_caption = (f"Real data: the 2020 Tsim Sha Tsui static recording (u-blox), {n_real} epochs, SPP initial fixes, "
                    f"{RADIUS_M:.0f} m radius; cross-street across the skymask's street axis at the static truth.")
    say()
    say(results_table(summary, caption=caption))
    say()
    say(paper)
    if real is not None:
        say()
        say(results_table(real, caption=real_caption))
    results = {
        "out": str(out),
        "archives": {k: str(v) for k, v in archives.items()},
        "n_epochs": len(sim.epochs),
        "streets": [{"id": s.id, "width_m": s.width_m, "axis_az_deg": s.axis_az_deg} for s in streets],
        "config": cfg,
        "summary": summary,
        "real_tst": real,
        "plots": [str(p) for p in plots],
        "csv": {"truth": str(out / "truth.csv"), "fixes": [str(p) for p in csvs]},
        "elapsed_s": time.perf_counter() - t_start,
    }
    (out / "results.json").write_text(json.dumps(results, indent=2))
    md = results_table(summary, caption=caption, markdown=True) + f"\n\n{paper}\n"
    if real is not None:
        md += "\n" + results_table(real, caption=real_caption, markdown=True) + "\n"
    (out / "table.md").write_text(md)
    say()
    say(f"look at it in the viewer: shadowmatch serve {' '.join(str(p) for p in archives.values())}, then open "
        f"http://127.0.0.1:8000/?dataset=synthetic (or run the demo with --serve)")
    say(f"done in {results['elapsed_s']:.0f} s. Plots: {out / 'plots'}  "
          f"({', '.join(p.name for p in plots)}); numbers: {out / 'results.json'}, {out / 'table.md'}; "
          f"CSVs for `shadowmatch evaluate`: {out / 'truth.csv'}, {out / 'fixes_*.csv'}")
    return results
