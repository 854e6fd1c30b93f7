"""``shadowmatch build`` (model → skymask archive) and ``shadowmatch skymask`` (look at one boundary).

Only argparse at import time: numba, trimesh, shapely and matplotlib are imported in the handlers.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import sys
from typing import Any

from shadowmatch.worker.loaders.cli import add_model_arguments, model_options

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
    p.add_argument("--json", action="store_true", help="print the build report as one JSON object")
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
    s.add_argument("--json", action="store_true", help="print JSON instead of a table")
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
    from shadowmatch.core.errors import InputError
    from shadowmatch.worker.build import build_archive, max_workers
    from shadowmatch.worker.grid import parse_bbox

    if args.workers is not None and not 1 <= args.workers <= max_workers():  # before the model is read
        raise InputError(f"--workers must be in [1, {max_workers()}] (four per CPU here), got {args.workers}")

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


def nearest_boundary(archive_path: str, lat_deg: float, lon_deg: float) -> dict[str, Any]:
    """The boundary at the outdoor grid point nearest to (lat, lon), as a JSON-able dict.

    Keys: lat_deg, lon_deg (of the grid point), query_dist_m, tile, point_index, ground_h_m,
    height_above_ground_m, n_az, az_deg, el_deg, dist_m (None = open sky). Raises
    :class:`~shadowmatch.core.errors.InputError` when no outdoor point lies in the tile or its eight
    neighbours.
    """
    import numpy as np

    from shadowmatch.core.errors import InputError
    from shadowmatch.core.geodesy import geodetic_to_enu
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.edges import bin_centers_deg
    from shadowmatch.core.tiles.scheme import TileId

    with ArchiveReader(archive_path) as ar:
        scheme = ar.scheme
        tile, _ = scheme.nearest_point(lon_deg, lat_deg)
        best: tuple[float, Any, int] | None = None
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                t = TileId(tile.z, tile.x + dx, tile.y + dy)
                if not (0 <= t.x < (1 << t.z) and 0 <= t.y < (1 << t.z)):
                    continue
                dec = ar.get_decoded(t)
                if dec is None or len(dec.point_index) == 0:
                    continue
                e, n, _ = geodetic_to_enu(dec.lat_deg, dec.lon_deg, 0.0, lat_deg, lon_deg, 0.0)
                d = np.hypot(e, n)
                i = int(np.argmin(d))
                if best is None or d[i] < best[0]:
                    best = (float(d[i]), dec, i)
        if best is None:
            raise InputError(
                f"no outdoor grid point near lat {lat_deg}, lon {lon_deg} in {archive_path} "
                f"(the archive covers {ar.metadata.get('bounds')})"
            )
        dist, dec, i = best
        el = dec.el_deg[i].astype(float)
        dm = dec.dist_m[i].astype(float)
        return {
            "lat_deg": float(dec.lat_deg[i]),
            "lon_deg": float(dec.lon_deg[i]),
            "query_dist_m": round(dist, 3),
            "tile": str(dec.tile),
            "point_index": int(dec.point_index[i]),
            "ground_h_m": float(dec.ground_h_m[i]),
            "height_above_ground_m": float(dec.boundaries.height_above_ground_m),
            "n_az": int(dec.n_az),
            "az_deg": [float(a) for a in bin_centers_deg(dec.n_az)],
            "el_deg": [round(float(v), 4) for v in el],
            "dist_m": [None if not math.isfinite(v) else round(float(v), 3) for v in dm],
        }


def sky_plot(result: dict[str, Any], path: Any = None, *, ax: Any = None) -> Any:
    """A polar sky plot of a boundary (Wang, Groves & Ziebart 2013, Fig. 5 style): centre = zenith,
    the horizon at the rim, north up, azimuth clockwise; buildings shaded grey.

    Draws into ``ax`` (a polar Axes) when given, else into a new figure (matplotlib's ``Figure``, not pyplot:
    no backend is chosen or forced); writes PNG to ``path`` (a path or a binary stream) when given. Returns
    the figure."""
    import numpy as np

    n = int(result["n_az"])
    el = np.asarray(result["el_deg"], dtype=float)
    step = 360.0 / n
    # Bin k holds the value at its centre; draw it as a step over [k, k+1)·step.
    edges_deg = np.arange(n + 1) * step
    th = np.radians(np.repeat(edges_deg, 2)[1:-1])
    r = 90.0 - np.repeat(el, 2)
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(5.5, 5.5))
        ax = fig.add_subplot(projection="polar")
    else:
        fig = ax.figure
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    th_c = np.append(th, th[0])
    r_c = np.append(r, r[0])
    ax.fill_between(th_c, r_c, 90.0, color="0.55", alpha=0.85, linewidth=0, label="buildings")
    ax.plot(th_c, r_c, color="k", linewidth=1.0)
    ax.set_rlim(0, 90)
    ax.set_rticks([0, 15, 30, 45, 60, 75, 90])
    ax.set_yticklabels(["90°", "75°", "60°", "45°", "30°", "15°", "0°"], fontsize=7)
    ax.set_xticks(np.radians(np.arange(0, 360, 45)))
    ax.set_xticklabels(["N", "NE", "E", "SE", "S", "SW", "W", "NW"])
    ax.set_title(
        f"Building boundary at {result['lat_deg']:.6f}, {result['lon_deg']:.6f}\n"
        f"{result['height_above_ground_m']:.1f} m above ground (centre = zenith)",
        fontsize=9,
    )
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=120, format="png")
    return fig


def _skymask(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import claim_stdout, input_path, output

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
