"""``shadowmatch build`` (model → skymask archive) and ``shadowmatch skymask`` (look at one boundary).

Only argparse at import time: numba, trimesh, shapely and matplotlib are imported in the handlers.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from typing import Any

from shadowmatch.cli.stdio import add_json_flag
from shadowmatch.worker.build import DEFAULT_TILE_FORMAT
from shadowmatch.worker.loaders.cli import add_model_arguments, model_options
from shadowmatch.worker.runmerge import DEFAULT_DIST_REL, DEFAULT_TOL_EL_DEG, MAX_RUN_TOLERANCE_DEG

__all__ = ["register"]

log = logging.getLogger("shadowmatch.worker.cli")


def register(subparsers: Any) -> None:
    """Add the ``build`` and ``skymask`` subcommands."""
    p = subparsers.add_parser(
        "build",
        help="build a skymask archive (PMTiles) from 3D city models",
        description="Lay a grid over the model, drop indoor points, compute every outdoor point's building "
        "boundary and write the tiles into one PMTiles archive. Resumable: rerun the same command after an "
        "interruption and it continues from OUT.staging/.",
    )
    p.add_argument("models", nargs="*", metavar="MODEL", help="model files (KML/KMZ, CityJSON, CityGML, GeoJSON, GPKG, "
                   "FlatGeobuf, GeoParquet, OBJ/PLY/glTF) or vector tiles (a Z/X/Y.pbf folder, .mbtiles, .pmtiles); "
                   "see --format")
    p.add_argument("-o", "--output", required=True, metavar="ARCHIVE.pmtiles", help="output archive (path or fsspec URL)")
    p.add_argument("--synthetic", action="store_true", help="build the embedded synthetic city instead of MODEL files")
    p.add_argument("--synthetic-size-m", type=float, default=400.0, help="side of the synthetic city [m] (default 400)")
    p.add_argument("--synthetic-seed", type=int, default=0, help="seed of the synthetic city (default 0)")
    p.add_argument("--spacing-m", type=float, default=1.0, help="grid spacing [m] (default 1)")
    p.add_argument("--height-m", type=float, default=1.5, help="candidate points above the terrain [m] (default 1.5)")
    p.add_argument("--n-az", type=int, default=360, help="azimuth bins (default 360: 1°)")
    p.add_argument("--run-tolerance-deg", type=float, default=None, metavar="DEG",
                   help="merge a boundary's runs where the decoded elevation stays within DEG of the exact one (and the "
                        f"distance within {DEFAULT_DIST_REL * 100:.0f} %%): fewer runs, faster decoding; at most "
                        f"{MAX_RUN_TOLERANCE_DEG} (default: 0, the exact runs, with tile format 2; "
                        f"{DEFAULT_TOL_EL_DEG} with tile format 1)")
    p.add_argument("--exact-runs", action="store_true", help="the kernel's exact runs (same as --run-tolerance-deg 0)")
    p.add_argument("--tile-format", type=int, choices=(1, 2, 3), default=DEFAULT_TILE_FORMAT, metavar="{1,2,3}",
                   help=f"tile format version: 2 (default {DEFAULT_TILE_FORMAT}: each run's end stored as its difference "
                        "from the end predicted from the edges, a quarter to two thirds of format 1's bytes on real "
                        "models), 3 (each boundary predicted from the one north of it: about 0.6x format 2's bytes on "
                        "real models, decoded at about 0.6x its speed) or 1 (more bytes, faster decoding; read by "
                        "older readers too). Every shadowmatch reader of this version or later reads all three")
    p.add_argument("--bbox", help="restrict to tiles intersecting minlon,minlat,maxlon,maxlat [deg]")
    p.add_argument("--margin-m", type=float, default=20.0, help="build tiles within this distance of a footprint [m] (default 20)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (default: CPU count; at most four per CPU)")
    p.add_argument("--scheduler", help="run on Dask distributed: a scheduler address, or 'local' for a LocalCluster")
    p.add_argument("--staging", help="staging area for per-tile results (path or fsspec URL; default OUT.staging)")
    p.add_argument("--keep-staging", action="store_true", help="keep the staging area after packing")
    p.add_argument("--name", help="archive name in the metadata (default: the output file's stem)")
    p.add_argument("--attribution", default="", help="attribution text for the metadata (model licence/source)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (there is none off a terminal, or with -q)")
    add_json_flag(p, "the build report")
    add_model_arguments(p)
    p.set_defaults(handler=_build)

    s = subparsers.add_parser(
        "skymask",
        help="print (and plot) the building boundary at the grid point nearest to a position",
        description="The boundary at the outdoor grid point nearest to --lat/--lon: per azimuth bin the "
        "elevation and horizontal distance of the highest building edge.",
    )
    s.add_argument("archive", metavar="ARCHIVE", help="a skymask archive (.pmtiles; '-': standard input)")
    s.add_argument("--lat", type=float, required=True, help="latitude [deg]")
    s.add_argument("--lon", type=float, required=True, help="longitude [deg]")
    add_json_flag(s, "the skymask (instead of a table)")
    s.add_argument("--format", choices=("table", "csv"), default="table",
                   help="table (for reading; left out with -q) or csv: az_deg,el_deg,dist_m, one row per azimuth "
                   "bin, dist_m empty for open sky (a horizon mask for QGIS, RTK base stations, …)")
    s.add_argument("-o", "--output", default="-", metavar="FILE",
                   help="where the table or CSV goes (default '-': standard output)")
    s.add_argument("--plot", metavar="FILE.png",
                   help="write a polar sky plot (centre = zenith, north up); '-': the PNG on standard output")
    s.set_defaults(handler=_skymask)


# --------------------------------------------------------------------------------------------------
# build
# --------------------------------------------------------------------------------------------------


def _build(args: argparse.Namespace) -> int:
    from shadowmatch.core.bbox import parse_bbox
    from shadowmatch.core.errors import InputError
    from shadowmatch.worker.build import build_archive, max_workers

    if args.workers is not None and not 1 <= args.workers <= max_workers():  # before the model is read
        raise InputError(f"--workers must be in [1, {max_workers()}] (four per CPU here), got {args.workers}")
    from shadowmatch.worker.heap import keep_freed_memory

    keep_freed_memory()  # this process is the command's own: it keeps what it frees (loading; --workers 1: the tiles)

    if args.synthetic:
        if args.models:
            raise InputError("give either MODEL files or --synthetic, not both")
        from shadowmatch.worker.synthetic import synthetic_city

        model = synthetic_city(seed=args.synthetic_seed, size_m=args.synthetic_size_m).model
        if args.ground_h_m is not None:
            from shadowmatch.worker.model import ConstantTerrain

            model.terrain = ConstantTerrain(float(args.ground_h_m))
    else:
        if not args.models:
            raise InputError("no MODEL files given (or use --synthetic for the embedded synthetic city)")
        from shadowmatch.worker.loaders.loading import load_model

        model = load_model(args.models, model_options(args))
    bbox = parse_bbox(args.bbox) if args.bbox else None
    from dataclasses import asdict

    from shadowmatch.cli.stdio import emit, show_progress

    rep = build_archive(
        model, args.output, spacing_m=args.spacing_m, height_m=args.height_m, n_az=args.n_az, bbox=bbox,
        margin_m=args.margin_m, workers=args.workers, scheduler=args.scheduler,
        run_tolerance_deg=0.0 if args.exact_runs else args.run_tolerance_deg, tile_format=args.tile_format,
        progress=show_progress(args, not args.no_progress),
        staging=args.staging, keep_staging=args.keep_staging, name=args.name, attribution=args.attribution,
    )
    result = {**asdict(rep), "bytes_per_boundary": rep.bytes_per_boundary, "outdoor_per_s": rep.outdoor_per_s,
              "n_skipped": rep.n_skipped}
    emit(args, result,
         f"{rep.out_path}: {rep.n_tiles} tiles, {rep.n_points:,} grid points, {rep.n_outdoor:,} outdoor, "
         f"{rep.archive_bytes:,} bytes ({rep.bytes_per_boundary:.1f} B per boundary), {rep.seconds:.1f} s "
         f"({rep.outdoor_per_s:,.0f} outdoor points/s)"
         + (f", {rep.cached_tiles} tiles resumed from staging" if rep.cached_tiles else "")
         + (f"; {rep.n_skipped} model features skipped (" + "; ".join(f"{n} × {p}" for p, n in rep.skipped.items())
            + ")" if rep.n_skipped else ""))
    return 0


# --------------------------------------------------------------------------------------------------
# skymask
# --------------------------------------------------------------------------------------------------


def _skymask(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import claim_stdout, input_path, output
    from shadowmatch.worker.boundary import nearest_boundary, sky_plot

    claim_stdout(args, args.plot, args.output if args.format == "csv" else None)  # refuses two outputs on stdout
    plot_to_stdout = args.plot is not None and args.plot == "-"
    res = nearest_boundary(str(input_path(args.archive, suffix=".pmtiles")), args.lat, args.lon)
    if args.plot:
        with output(args.plot, "wb") as f:
            sky_plot(res, f)
    if plot_to_stdout:  # the PNG is the output
        return 0
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
        return 0
    quiet = bool(getattr(args, "quiet", False))
    where = (f"grid point {res['lat_deg']:.7f}, {res['lon_deg']:.7f} (tile {res['tile']}, point {res['point_index']}, "
             f"{res['query_dist_m']:.2f} m from the query), ground {res['ground_h_m']:.2f} m, "
             f"{res['height_above_ground_m']:.2f} m above it")
    rows = list(zip(res["az_deg"], res["el_deg"], res["dist_m"], strict=True))
    if args.format == "csv":  # data: written even with -q; what it is goes to stderr
        with output(args.output) as out:
            out.write("az_deg,el_deg,dist_m\n")
            for a, e, d in rows:
                out.write(f"{a:.4f},{e:.4f},{'' if d is None else f'{d:.3f}'}\n")
        if not quiet:
            print(f"{where}; {len(rows)} azimuth bins", file=sys.stderr)
    elif not quiet or args.output != "-":  # the table is for reading: -q leaves it out on the terminal
        with output(args.output) as out:
            out.write(where + "\n")
            out.write(f"{'az_deg':>8} {'el_deg':>8} {'dist_m':>10}\n")
            for a, e, d in rows:
                out.write(f"{a:8.2f} {e:8.3f} {'open sky' if d is None else f'{d:10.2f}':>10}\n")
    if args.plot and not quiet:
        print(f"sky plot written to {os.path.abspath(args.plot)}", file=sys.stderr if args.output == "-" else sys.stdout)
    return 0
