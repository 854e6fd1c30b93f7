"""``shadowmatch inspect ARCHIVE [--json] [--verify]``: what an archive holds, and whether it is intact.

``ARCHIVE`` may be ``-`` (the archive on standard input)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from shadowmatch.cli.stdio import add_json_flag

__all__ = ["register"]


def register(sub: Any) -> None:
    p = sub.add_parser(
        "inspect",
        help="show an archive's metadata and sizes; --verify decodes every tile",
        description="Show an archive's metadata, tile count, outdoor points and bytes per boundary.",
    )
    p.add_argument("archive", help="a .pmtiles archive written by `shadowmatch build` ('-': standard input)")
    add_json_flag(p, "the summary")
    p.add_argument("--verify", action="store_true", help="decode every tile and check its checksum and contents")
    p.set_defaults(handler=run)


def inspect_archive(path: str, verify: bool = False) -> dict[str, Any]:
    """Summary of an archive; with ``verify``, every tile decoded (errors listed, not raised)."""
    from shadowmatch.core.errors import TileFormatError
    from shadowmatch.core.tiles.archive import ArchiveReader
    from shadowmatch.core.tiles.tileformat import decode_tile, verify_tile

    t0 = time.perf_counter()
    with ArchiveReader(path, cache_tiles=1) as r:
        n_outdoor = 0
        n_points = 0
        payload_bytes = 0
        failures: list[dict[str, str]] = []
        for tile, payload in r.iter_payloads():
            payload_bytes += len(payload)
            try:
                h = verify_tile(payload, expect=tile)
                n_outdoor += h.n_outdoor
                n_points += h.points_per_side**2
                if verify:
                    d = decode_tile(payload, scheme=r.scheme)
                    _ = d.el_deg, d.dist_m
            except TileFormatError as exc:
                failures.append({"tile": str(tile), "error": f"{type(exc).__name__}: {exc}"})
        meta = r.metadata
        n_tiles = len(r)
    return {
        "archive": str(path),
        "metadata": meta,
        "tiles": n_tiles,
        "grid_points": n_points,
        "outdoor_points": n_outdoor,
        "payload_bytes": payload_bytes,
        "bytes_per_outdoor_boundary": payload_bytes / n_outdoor if n_outdoor else None,
        "verified": verify,
        "datum": _datum(meta),
        "failures": failures,
        "seconds": round(time.perf_counter() - t0, 3),
    }


def _datum(meta: dict[str, Any]) -> dict[str, Any]:
    """The archive's vertical datum and the height offset matching starts from at its centre (its prior:
    :func:`shadowmatch.core.match.datum.height_offset_prior`), with the EGM96 geoid there."""
    from shadowmatch.core.geoid import geoid_undulation_m
    from shadowmatch.core.match.datum import height_offset_prior

    b = meta.get("bounds")
    if not (isinstance(b, list) and len(b) == 4):
        return {"height_datum": meta.get("height_datum")}
    lon, lat = 0.5 * (float(b[0]) + float(b[2])), 0.5 * (float(b[1]) + float(b[3]))
    prior = height_offset_prior(meta, lat, lon)
    return {"height_datum": meta.get("height_datum"), "geoid_undulation_m": round(float(geoid_undulation_m(lat, lon)), 2),
            "height_offset_prior_m": round(prior.offset_m, 2), "height_offset_source": prior.source,
            "estimated_by_matching": prior.estimable}


def run(args: argparse.Namespace) -> int:
    from shadowmatch.cli.stdio import input_path

    info = inspect_archive(str(input_path(args.archive, suffix=".pmtiles")), verify=args.verify)
    if args.archive == "-":
        info["archive"] = "-"
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        m = info["metadata"]
        print(f"archive      {info['archive']}")
        print(f"name         {m.get('name')}  (build {m.get('build_id')}, {m.get('build_time')})")
        print(f"bounds       {m.get('bounds')}")
        print(f"grid         zoom {m.get('zoom')}, {m.get('points_per_side')}² points per tile, "
              f"{m.get('grid_spacing_m')} m spacing, {m.get('n_az')} azimuth bins, tile format "
              f"{m.get('format_version')}")
        print(f"model        {', '.join(map(str, m.get('model_sources', [])))} ({m.get('model_crs')}, "
              f"heights {m.get('height_datum')})")
        d = info["datum"]
        if "height_offset_prior_m" in d:
            print(f"datum        heights {d['height_datum']}; EGM96 geoid {d['geoid_undulation_m']:+.2f} m at the centre; "
                  f"matching starts from {d['height_offset_prior_m']:+.2f} m ({d['height_offset_source']})"
                  + ("; a batch with pseudoranges estimates it" if d["estimated_by_matching"] else ""))
        print(f"tiles        {info['tiles']}")
        print(f"points       {info['grid_points']} grid, {info['outdoor_points']} outdoor")
        bpb = info["bytes_per_outdoor_boundary"]
        print(f"size         {info['payload_bytes']} payload bytes"
              + (f", {bpb:.1f} bytes per outdoor boundary ({360 / bpb:.1f}× smaller than 360 B raw)" if bpb else ""))
        if args.verify:
            status = "OK" if not info["failures"] else f"{len(info['failures'])} FAILED"
            print(f"verify       {status} ({info['tiles']} tiles decoded in {info['seconds']} s)")
    for f in info["failures"]:
        print(f"shadowmatch inspect: tile {f['tile']} is bad: {f['error']}", file=sys.stderr)
    return 1 if info["failures"] else 0
