"""``shadowmatch evaluate --truth TRUTH --est EST.csv…``: accuracy of fixes against the truth."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    p = sub.add_parser(
        "evaluate",
        help="accuracy of fix CSVs against truth: availability, horizontal/along/cross errors, success rates",
        description="Compare one or more fix CSVs (from `shadowmatch match`) with a truth CSV (from `shadowmatch "
        "simulate`, or GPS TOW,TOW,lat,lon,h rows). Prints a table (also for the initial, conventional fix), "
        "writes JSON and PNG plots.",
    )
    p.add_argument("--truth", required=True, help="truth CSV ('-': standard input)")
    p.add_argument("--est", required=True, nargs="+", help="fix CSVs (one per scheme; one of them may be '-')")
    p.add_argument("--label", nargs="*", help="labels for the fix CSVs (default: scheme[+filter])")
    p.add_argument("--street", choices=("auto", "given", "truth", "heading", "skymask", "est"), default="auto",
                   help="where the street direction comes from (default: truth column, heading, skymask, est)")
    p.add_argument("--street-azimuth-deg", type=float, help="the street's azimuth (implies --street given)")
    p.add_argument("--archive", type=Path, help="archive for skymask street axes and plots")
    p.add_argument("--max-dt-s", type=float, default=0.5, help="largest time difference to pair a fix with truth")
    p.add_argument("--static", action="store_true",
                   help="the receiver did not move: the truth's mean position applies to every fix (also outside "
                   "the truth file's time span)")
    p.add_argument("--json", nargs="?", const="-", default=None, metavar="FILE",
                   help="the metrics as JSON: on standard output instead of the table (--json or --json -), or "
                   "into FILE beside the table")
    p.add_argument("--plot-dir", type=Path, help="write PNG plots here (success bars; with --obs and --archive: "
                   "score map and sky plot of one epoch)")
    p.add_argument("--obs", type=Path, help="the observations (JSON Lines) for the score map and sky plot")
    p.add_argument("--epoch", type=int, default=0, help="which epoch of --obs to plot (index)")
    p.add_argument("--scheme", default="ss33", help="scheme for the score map (default ss33)")
    p.set_defaults(handler=run)


def evaluate_files(truth_path: Path, est_paths: list[Path], labels: list[str] | None, *, street: str = "auto",
                   street_azimuth_deg: float | None = None, tiles: Any = None, max_dt_s: float = 0.5,
                   static: bool = False) -> dict[str, dict[str, Any]]:
    """Metrics per fix file plus 'conventional' (the first file's initial fixes)."""
    from shadowmatch.evaluation.metrics import compare, error_stats
    from shadowmatch.evaluation.tables import read_fixes_csv, read_truth_csv

    truth = read_truth_csv(truth_path)
    ests: dict[str, Any] = {}
    for k, ep in enumerate(est_paths):
        est = read_fixes_csv(ep)
        label = labels[k] if labels and k < len(labels) else est.label
        while label in ests or label == "conventional":
            label += "'"
        ests[label] = est
    errors = compare(truth, ests, street=street, azimuth_deg=street_azimuth_deg, tiles=tiles,  # type: ignore[arg-type]
                     max_dt_s=max_dt_s, static=static)
    return {label: error_stats(es) for label, es in errors.items()}


def run(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import input_path, is_stdio, say
    from shadowmatch.core.errors import InputError
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.evaluation.tables import results_table

    if sum(is_stdio(p) for p in [args.truth, *args.est]) > 1:
        raise InputError("only one of --truth and --est can be '-' (standard input)")
    json_stdout = args.json is not None and is_stdio(args.json)
    src = ArchiveReader(args.archive) if args.archive else None
    try:
        res = evaluate_files(input_path(args.truth), [input_path(p) for p in args.est], args.label, street=args.street,
                             street_azimuth_deg=args.street_azimuth_deg, tiles=src, max_dt_s=args.max_dt_s,
                             static=args.static)
        if json_stdout:
            print(json.dumps(res, indent=2))
        else:
            print(results_table(res, caption=f"Fixes against {args.truth}."))
            if args.json:
                Path(args.json).write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
        if args.plot_dir:
            _plots(args, res, src, say=lambda text: say(args, text, stdout_is_data=json_stdout))
    finally:
        if src is not None:
            src.close()
    return 0


def _plots(args: argparse.Namespace, res: dict[str, dict[str, Any]], src: Any, say: Any = print) -> None:

    from shadowmatch.evaluation.plots import plot_epoch_skyplot, plot_score_map, plot_success_bars

    args.plot_dir.mkdir(parents=True, exist_ok=True)
    written = [args.plot_dir / "success_rates.png"]
    plot_success_bars(res, written[-1])
    if args.obs and src is not None:
        from shadowmatch.cli.stdio import input_path
        from shadowmatch.core.errors import InputError
        from shadowmatch.core.match.matching import MatchConfig, match_scored, score_epoch
        from shadowmatch.core.obs.obsio import read_observations
        from shadowmatch.evaluation.metrics import nearest_truth
        from shadowmatch.evaluation.simulation import boundary_at
        from shadowmatch.evaluation.tables import read_truth_csv

        epochs = read_observations([input_path(args.obs)])
        if not 0 <= args.epoch < len(epochs):
            raise InputError(f"--epoch must be in [0, {len(epochs) - 1}]")
        ep = epochs[args.epoch]
        truth = read_truth_csv(input_path(args.truth))
        j = int(nearest_truth(truth, [ep.gps_millis or 0.0])[0][0])
        tl = (float(truth.lat_deg[j]), float(truth.lon_deg[j]))
        cfg = MatchConfig(scheme=args.scheme)
        es = score_epoch(ep, src, cfg)
        if es.ok:
            fix = match_scored(es, cfg)
            written.append(args.plot_dir / "score_map.png")
            plot_score_map(es, written[-1], truth_latlon=tl, fix=fix,
                           title=f"{args.scheme} scores, epoch {args.epoch} ({ep.utc:%H:%M:%S})")
        b = boundary_at(src, *tl)
        if b is not None:
            thr = es.threshold_dbhz or 40.0
            written.append(args.plot_dir / "skyplot.png")
            plot_epoch_skyplot(ep, b[0], written[-1], threshold_dbhz=thr,
                               title=f"boundary at truth, epoch {args.epoch}; weak < {thr:.0f} dB-Hz")
    say("plots: " + ", ".join(str(w) for w in written))
