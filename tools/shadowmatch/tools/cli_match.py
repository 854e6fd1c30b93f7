"""``shadowmatch match --archive ARCHIVE INPUT… -o OUT.{csv,jsonl,geojson,gpx,kml,nmea,pos}``: shadow-match
observation files.

The output's format comes from ``--format`` or the extension of ``-o`` (:mod:`shadowmatch.core.fixformats`);
``-`` as an INPUT reads standard input; ``-o -`` (CSV unless ``--format``) or ``--jsonl -`` writes to standard
output; ``--json`` prints the summary as JSON."""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
from pathlib import Path
from typing import Any

from shadowmatch.cli.stdio import add_json_flag
from shadowmatch.core.fixformats import FORMATS


def register(sub: Any) -> None:
    from shadowmatch.core.obs.readers import readable_formats

    p = sub.add_parser(
        "match",
        help="shadow-match observation files against a skymask archive; write the fixes (CSV, GPX, KML, NMEA, …)",
        description=f"Read observation files ({readable_formats()}; Android raw measurements with --nav), "
        "shadow-match every epoch against ARCHIVE and write the fixes with their uncertainty to OUT: CSV (utc, "
        "lat_deg, lon_deg, h_m, uncertainty, init_lat_deg, init_lon_deg, quality, counts, reason), JSON Lines, "
        "GeoJSON, GPX, KML, NMEA (GGA/RMC/GST) or RTKLIB .pos, by its extension or --format.",
    )
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="observation files (any mix; '-': standard input)")
    p.add_argument("--archive", type=Path, help="skymask archive (.pmtiles)")
    p.add_argument("--skymask", type=Path, metavar="TABLE.csv",
                   help="instead of an archive: a horizon mask (az_deg, el_deg[, dist_m] per row, as `shadowmatch "
                   "skymask --format csv` writes it) for a receiver without a 3D model, at its initial fixes' median")
    p.add_argument("--skymask-at", metavar="LAT,LON", help="with --skymask: where the mask was taken [deg]")
    p.add_argument("-o", "--output", required=True,
                   help="output file ('-': standard output); its extension names the format: "
                   ".csv .jsonl .geojson .gpx .kml .nmea .pos")
    p.add_argument("--format", choices=FORMATS, default=None,
                   help="output format (default: from the extension of -o; csv for '-')")
    p.add_argument("--nav", nargs="*", type=Path, default=[],
                   help="RINEX navigation files for RINEX observations and Android GnssLogger Raw lines")
    from shadowmatch.core.obs.readers import READERS

    p.add_argument("--input-format", choices=tuple(READERS),
                   help="force the input format (default: from each file's content)")
    from shadowmatch.core.match.schemes import SCHEMES

    p.add_argument("--scheme", choices=tuple(SCHEMES), type=str.lower, default=None,
                   help="scoring scheme: " + "; ".join(f"{k}: {v.summary}" for k, v in SCHEMES.items()))
    p.add_argument("--score-matrix", help="own discrete matrix as JSON, e.g. '[[1,0.5,0],[0,0.5,1]]'")
    p.add_argument("--radius-m", type=float, default=None, help="search radius [m] (default 30)")
    p.add_argument("--search", choices=("circle", "street"), default=None)
    p.add_argument("--filter", choices=("none", "grid", "particle", "smoother"), default=None,
                   help="over time (default: the forward–backward smoother; grid/particle: causal filters)")
    p.add_argument("--motion", choices=("static", "walk", "drive"), default=None, help="filter motion model")
    p.add_argument("--cn0-threshold", default=None, help="weak/strong split [dB-Hz] or 'auto'")
    p.add_argument("--elevation-mask-deg", type=float, default=None)
    p.add_argument("--estimator", choices=("auto", "top_mean", "weighted", "max"), default=None)
    p.add_argument("--prior", choices=("none", "initial"), default=None, help="use the initial fix as a prior")
    p.add_argument("--cn0-model", type=Path, help="P(LOS | C/N0) JSON from `shadowmatch fit-cn0 LABELS.csv`")
    p.add_argument("--calibration", type=Path,
                   help="receiver calibration JSON from `shadowmatch fit-cn0 --archive` (default: calibrate on the input)")
    p.add_argument("--no-calibration", action="store_true", help="use the shipped receiver model as it is")
    p.add_argument("--no-ranging", action="store_true", help="visibility only: leave pseudoranges out")
    p.add_argument("--antenna-height-m", type=float, default=None, help="antenna height above ground [m]")
    p.add_argument("--height-offset-m", type=float, default=None, help="added to model heights (MSL → ellipsoid)")
    p.add_argument("--config", type=Path, help="MatchConfig as JSON (options given here override it)")
    p.add_argument("--jsonl", help="also write the fixes as JSON Lines ('-': standard output)")
    add_json_flag(p, "the summary (counts, settings, no-fix reasons)")
    p.set_defaults(handler=run)


def build_config(args: argparse.Namespace) -> Any:
    from shadowmatch.core.errors import InputError
    from shadowmatch.core.match.matching import MatchConfig
    from shadowmatch.core.match.scoring import CN0Model

    base: dict[str, Any] = {}
    if args.config:
        try:
            base = json.loads(args.config.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the config {args.config}: {exc}") from None
    over = {
        "scheme": args.scheme, "radius_m": args.radius_m, "search": args.search, "filter": args.filter,
        "motion": args.motion, "elevation_mask_deg": args.elevation_mask_deg, "estimator": args.estimator,
        "prior": args.prior, "height_offset_m": args.height_offset_m, "antenna_height_m": args.antenna_height_m,
        "calibrate": "off" if (args.no_calibration or args.calibration) else None,
        "ranging": "off" if args.no_ranging else None,
    }
    base.update({k: v for k, v in over.items() if v is not None})
    if args.cn0_threshold is not None:
        base["cn0_threshold_dbhz"] = "auto" if args.cn0_threshold == "auto" else float(args.cn0_threshold)
    if args.score_matrix:
        try:
            base["score_matrix"] = json.loads(args.score_matrix)
        except ValueError:
            raise InputError("--score-matrix must be JSON, e.g. '[[1,0.5,0],[0,0.5,1]]'") from None
    if args.cn0_model:
        try:
            base["cn0_model"] = CN0Model.model_validate_json(args.cn0_model.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the C/N0 model {args.cn0_model}: {exc}") from None
    try:
        cfg = MatchConfig.model_validate(base)
    except ValueError as exc:
        raise InputError(f"invalid matching options: {exc}") from None
    if args.calibration:
        from shadowmatch.core.match.calibration import Calibration

        try:
            cal = Calibration.model_validate_json(args.calibration.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"cannot read the receiver calibration {args.calibration}: {exc}") from None
        cfg = cal.apply(cfg)
    return cfg


def skymask_archive(args: argparse.Namespace, epochs: list[Any], cfg: Any, folder: Path) -> Path:
    """``--skymask``: the horizon mask as an archive about the mask's place (:mod:`shadowmatch.tools.maskarchive`)."""
    from shadowmatch.core.errors import InputError
    from shadowmatch.tools.maskarchive import MAX_SPREAD_M, archive_from_skymask, mask_place, read_skymask_csv

    try:
        table = read_skymask_csv(args.skymask.read_text(encoding="utf-8"), source=str(args.skymask))
    except OSError as exc:
        raise InputError(f"cannot read the skymask table {args.skymask}: {exc.strerror}") from None
    fixed = [e.fix for e in epochs if e.fix is not None]
    if args.skymask_at:
        try:
            lat, lon = (float(v) for v in args.skymask_at.split(","))
        except ValueError:
            raise InputError(f"--skymask-at must be LAT,LON in degrees, got {args.skymask_at!r}") from None
        spread = mask_place([f.lat_deg for f in fixed] or [lat], [f.lon_deg for f in fixed] or [lon])[2]
    else:
        lat, lon, spread = mask_place([f.lat_deg for f in fixed], [f.lon_deg for f in fixed])
    if spread > MAX_SPREAD_M:
        raise InputError(f"the initial fixes spread {spread:.0f} m: a horizon mask describes one place (at most "
                         f"{MAX_SPREAD_M:.0f} m); split the recording, or use an archive of a 3D model")
    search_m = max(float(cfg.search.radius_m), float(cfg.search.max_radius_m))
    extent_m = max(60.0, spread + search_m + 10.0)
    return archive_from_skymask(table, lat, lon, folder / "skymask.pmtiles", extent_m=extent_m,
                                name=f"horizon mask {args.skymask.name}")


def run(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import claim_stdout, emit, input_path, is_stdio, output, output_path
    from shadowmatch.core.fixformats import format_for, write_fixes
    from shadowmatch.core.match.matching import match_epochs
    from shadowmatch.core.obs.observations import ReadStats
    from shadowmatch.core.obs.obsio import read_observations
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.evaluation.tables import write_fixes_csv
    from shadowmatch.tools.nofix import group_reasons

    to_stdout = claim_stdout(args, args.output, args.jsonl)
    if (args.archive is None) == (args.skymask is None):
        from shadowmatch.core.errors import InputError

        raise InputError("give --archive ARCHIVE.pmtiles (a 3D model's skymask tiles) or --skymask TABLE.csv "
                         "(a horizon mask)")
    out_format = format_for(args.output, args.format or ("csv" if is_stdio(args.output) else None))
    cfg = build_config(args)
    stats = ReadStats()
    epochs = read_observations([input_path(p) for p in args.inputs], args.input_format, nav=args.nav, stats=stats)
    with contextlib.ExitStack() as stack:
        archive = args.archive
        if args.skymask is not None:  # a receiver without a model: its horizon mask as an archive
            archive = skymask_archive(args, epochs, cfg, Path(stack.enter_context(tempfile.TemporaryDirectory())))
        src = stack.enter_context(ArchiveReader(archive))
        fixes = match_epochs(epochs, src, cfg)
        height_datum = src.metadata.get("height_datum")
    if out_format == "csv":
        with output_path(args.output, suffix=".csv") as out_csv:
            write_fixes_csv(fixes, out_csv)
    else:
        with output(args.output) as out_stream:
            write_fixes(fixes, out_stream, out_format, height_datum=height_datum)
    if args.jsonl:
        with output(args.jsonl) as out:
            for fx in fixes:
                out.write(fx.model_dump_json() + "\n")
    n_ok = sum(f.ok for f in fixes)
    reasons = group_reasons(f.reason for f in fixes if not f.ok)
    quality: dict[str, int] = {}
    for f in fixes:
        quality[f.quality] = quality.get(f.quality, 0) + 1
    levels = ", ".join(f"{k} {quality[k]}" for k in ("good", "fair", "poor", "conventional", "none") if k in quality)
    msg = (f"{len(fixes)} epochs, {n_ok} fixes ({levels}; {cfg.scoring.scheme}, filter {cfg.filter.kind}) -> {args.output} "
           f"({out_format})")
    if reasons:
        msg += "; no fix: " + ", ".join(f"{k} ({v})" for k, v in reasons.items())  # most frequent first
    emit(args, {"epochs": len(fixes), "fixes": n_ok, "quality": quality, "scheme": cfg.scoring.scheme, "filter": cfg.filter.kind,
                "output": args.output, "format": out_format, "jsonl": args.jsonl, "no_fix": reasons,
                "reader": stats.summary()},
         msg, stdout_is_data=to_stdout)
    return 0
