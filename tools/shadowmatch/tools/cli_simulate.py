"""``shadowmatch simulate``: simulated observations (JSON Lines epochs) and truth (CSV) in a city."""

from __future__ import annotations

import argparse
import math
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from shadowmatch.cli.stdio import add_json_flag
from shadowmatch.worker.loaders.cli import add_model_arguments, model_options


def _latlon(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    if not (-90 <= a <= 90 and -180 <= b <= 180):
        raise argparse.ArgumentTypeError(f"LAT,LON out of range: {text!r}")
    return a, b


def register(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate GNSS observations (LOS, diffraction, NLOS, noise) and initial fixes in a city",
        description="Simulate what a receiver would observe at static sites or along a walk (for example both "
        "footpaths of a street) from a skymask archive (or a model, built first): satellites from a broadcast "
        "ephemeris file (--nav) or a deterministic synthetic GPS/Galileo/BeiDou constellation. Writes JSON Lines "
        "epochs (input for `shadowmatch match`) and a truth CSV (input for `shadowmatch evaluate`).",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--archive", type=Path, help="skymask archive (.pmtiles)")
    src.add_argument("--model", type=Path, nargs="+", metavar="MODEL",
                     help="3D city model files: an archive is built first (see the model options below)")
    src.add_argument("--synthetic", action="store_true", help="the worker's synthetic city (built first)")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--site", type=_latlon, action="append", help="static site LAT,LON (repeatable)")
    where.add_argument("--walk", type=_latlon, nargs="+", metavar="LAT,LON", help="walk along this polyline")
    where.add_argument("--footpaths", type=_latlon, nargs=2, metavar="LAT,LON",
                       help="a street's centre-line ends: walk along both footpaths (there on one, back on the other)")
    where.add_argument("--synthetic-footpaths", action="store_true",
                       help="with --synthetic: paired static sites on both footpaths of every street")
    p.add_argument("--street-width-m", type=float, default=20.0, help="with --footpaths: face-to-face width [m]")
    p.add_argument("--footpath-offset-m", type=float, default=1.5, help="with --footpaths: footpath to facade [m]")
    p.add_argument("--start", default="2024-05-01T03:00:00Z", help="first epoch, UTC ISO 8601")
    p.add_argument("--duration-s", type=float, default=60.0, help="static sites: how long [s]")
    p.add_argument("--interval-s", type=float, default=1.0, help="epoch interval [s]")
    p.add_argument("--speed-mps", type=float, default=1.4, help="walking speed [m/s]")
    p.add_argument("--nav", nargs="*", type=Path, default=[], help="RINEX navigation files (else synthetic)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init-across-sigma-m", type=float, default=None, help="initial fix error across the street")
    p.add_argument("--init-along-sigma-m", type=float, default=None, help="initial fix error along the street")
    p.add_argument("--p-reflection", type=float, default=None, help="probability a blocked signal is reflected")
    p.add_argument("--cn0-sigma-db", type=float, default=None)
    p.add_argument("--tracking-threshold-dbhz", type=float, default=None)
    p.add_argument("--report-covariance", action="store_true", help="initial fixes carry their true covariance")
    p.add_argument("-o", "--output", required=True, help="epochs as JSON Lines ('-': standard output)")
    p.add_argument("--truth", required=True, help="truth CSV ('-': standard output)")
    add_json_flag(p, "the summary (epochs, tracks, satellites)")
    add_model_arguments(p, title="model options (with --model)")
    p.set_defaults(handler=run)


def _footpath_tracks(a: tuple[float, float], b: tuple[float, float], width_m: float, offset_m: float,
                     ) -> tuple[list[list[tuple[float, float]]], list[float]]:
    from shadowmatch.core.geodesy import enu_to_geodetic, geodetic_to_enu
    from shadowmatch.core.match.street import StreetFrame

    e, n, _ = geodetic_to_enu(b[0], b[1], 0.0, a[0], a[1], 0.0)
    az_deg = math.degrees(math.atan2(float(e), float(n)))
    uc = StreetFrame(az_deg).across
    off = width_m / 2 - offset_m
    tracks = []
    for side, (p0, p1) in ((-1, ((0.0, 0.0), (float(e), float(n)))), (1, ((float(e), float(n)), (0.0, 0.0)))):
        pts = []
        for q in (p0, p1):
            la, lo, _ = enu_to_geodetic(q[0] + side * off * uc[0], q[1] + side * off * uc[1], 0.0, a[0], a[1], 0.0)
            pts.append((float(la), float(lo)))
        tracks.append(pts)
    return tracks, [az_deg % 180.0] * 2


def run(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import claim_stdout, emit, output_path
    from shadowmatch.core.errors import InputError
    from shadowmatch.core.obs.obsio import write_jsonl
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.evaluation.simulation import SimParams, simulate, synthetic_footpath_sites, walk_path
    from shadowmatch.evaluation.tables import write_truth_csv

    to_stdout = claim_stdout(args, args.output, args.truth)
    try:
        start = datetime.fromisoformat(args.start.replace("Z", "+00:00"))
    except ValueError:
        raise InputError(f"--start must be an ISO 8601 time, got {args.start!r}") from None
    if start.tzinfo is None:
        start = start.replace(tzinfo=UTC)
    over = {
        "init_across_sigma_m": args.init_across_sigma_m, "init_along_sigma_m": args.init_along_sigma_m,
        "p_reflection": args.p_reflection, "cn0_sigma_db": args.cn0_sigma_db,
        "tracking_threshold_dbhz": args.tracking_threshold_dbhz,
    }
    kw: dict[str, Any] = {k: v for k, v in over.items() if v is not None}
    if args.report_covariance:
        kw["init_report"] = "covariance"
    try:
        params = SimParams(**kw)
    except ValueError as exc:
        raise InputError(f"invalid simulation parameters: {exc}") from None
    if args.interval_s <= 0 or args.duration_s <= 0:
        raise InputError("--interval-s and --duration-s must be positive")
    tmp = None
    archive = args.archive
    city = None
    if args.model or args.synthetic:
        try:
            from shadowmatch.worker.build import build_archive
        except ImportError as exc:
            raise InputError(f"building an archive from a model needs the worker extra: {exc}") from None
        tmp = tempfile.TemporaryDirectory()
        archive = Path(tmp.name) / "model.pmtiles"
        if args.synthetic:
            from shadowmatch.worker.synthetic import synthetic_city

            city = synthetic_city()
            model = city.model
        else:
            from shadowmatch.worker.loaders.loading import load_model

            model = load_model(args.model, model_options(args))
        build_archive(model, archive, progress=False)
    if args.synthetic_footpaths and city is None:
        raise InputError("--synthetic-footpaths needs --synthetic")
    n_static = max(1, round(args.duration_s / args.interval_s))
    headings = None
    sides = None
    if args.site:
        tracks = [[s] * n_static for s in args.site]
    elif args.synthetic_footpaths:
        sites, axes, sides = synthetic_footpath_sites(city)
        tracks = [[s] * n_static for s in sites]
        headings = [[a] * n_static for a in axes]
    else:
        if args.walk:
            polylines, axes = [list(args.walk)], None
        else:
            polylines, axes = _footpath_tracks(args.footpaths[0], args.footpaths[1], args.street_width_m,
                                               args.footpath_offset_m)
            sides = [-1, 1]
        tracks, headings = [], []
        for k, pl in enumerate(polylines):
            pos, head = walk_path(pl, args.speed_mps, args.interval_s)
            tracks.append(pos)
            headings.append([axes[k]] * len(pos) if axes else [h % 180.0 for h in head])
    with ArchiveReader(archive) as src:
        res = simulate(src, tracks, start, args.interval_s, params=params, nav=args.nav, seed=args.seed,
                       headings_deg=headings, sides=sides)
    if tmp is not None:
        tmp.cleanup()
    if not res.epochs:
        raise InputError("no epochs simulated: every position is indoors or outside the archive")
    with output_path(args.output, suffix=".jsonl") as out:
        write_jsonl(res.epochs, out)
    with output_path(args.truth, suffix=".csv") as out:
        write_truth_csv(res.truth, out)
    n_sat = sum(len(e.satellites) for e in res.epochs) / len(res.epochs)
    n_trk = sum(sum(s.tracked for s in e.satellites) for e in res.epochs) / len(res.epochs)
    emit(args, {"epochs": len(res.epochs), "tracks": len(tracks), "satellites_per_epoch": round(n_sat, 2),
                "tracked_per_epoch": round(n_trk, 2), "output": args.output, "truth": args.truth},
         f"{len(res.epochs)} epochs on {len(tracks)} tracks ({n_sat:.1f} satellites, {n_trk:.1f} tracked per epoch) "
         f"-> {args.output}, truth -> {args.truth}", stdout_is_data=to_stdout)
    return 0
