"""Decode speed of the JavaScript tile decoder (js/tileformat) beside the Python one, same tiles, same run.

Usage: python benchmarks/decode_js.py [--source canyon|synthetic|tst] [--tiles K] [--reps R] [--rounds N]
                                     [--tile-format 1|2|3]

Encodes the tiles of ``--source`` (as benchmarks/tile_size.py makes them) to format v1 (or v2, v3), writes the payloads
to a temporary folder, decodes them with ``shadowmatch.core.tiles.tileformat.decode_tile`` here and with
``node js/tileformat/bench/decode.mjs`` there, and prints outdoor boundaries per second on one core (CPU
time of each process, best of R, after a warm-up) for elevations only and elevations + distances, and the
ratio JS / Python. The two decoders take turns N times (rounds) and each keeps its best, so that a burst of load
on a shared machine does not land on one of them only. Needs node and ``npm ci --prefix js``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from shadowmatch.core.tiles.tileformat import decode_tile, encode_tile
from tile_size import SOURCES, tiles_for_source

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "js" / "tileformat" / "bench" / "decode.mjs"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--source", choices=SOURCES, default="canyon")
    ap.add_argument("--tiles", type=int, default=12, help="at most this many tiles (the fullest)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tile-format", type=int, choices=(1, 2, 3), default=1)
    args = ap.parse_args()
    node = shutil.which("node")
    if node is None or not (REPO / "js" / "node_modules" / "fzstd").is_dir():
        print("skip: needs node and `npm ci --prefix js`")
        return 0
    tbs = tiles_for_source(args.source, args.tiles)
    if tbs is None:
        return 0
    payloads = [encode_tile(t, version=args.tile_format) for t in tbs]
    n_out = sum(t.n_outdoor for t in tbs)
    n_az = tbs[0].n_az
    print(f"source {args.source}, format {args.tile_format}: {len(payloads)} tiles, {n_out:,} outdoor boundaries of {n_az} bins, "
          f"{sum(map(len, payloads)) / n_out:.1f} B each")

    clock = time.process_time

    def rate(fn) -> float:
        fn()
        best = float("inf")
        for _ in range(args.reps):
            t = clock()
            fn()
            best = min(best, clock() - t)
        return n_out / best

    py_el = py_all = 0.0
    js: dict = {}
    with tempfile.TemporaryDirectory() as td:
        for i, p in enumerate(payloads):
            (Path(td) / f"{i:04d}.smsk").write_bytes(p)
        for _ in range(args.rounds):
            py_el = max(py_el, rate(lambda: [decode_tile(p).el_deg for p in payloads]))
            py_all = max(py_all, rate(lambda: [(lambda d: (d.el_deg, d.dist_m))(decode_tile(p)) for p in payloads]))
            out = subprocess.run([node, str(BENCH), td, str(args.reps)], capture_output=True, text=True, check=True)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            js = r if not js else {k: max(v, r[k]) if k.endswith("_per_s") else v for k, v in js.items()}
    assert js["boundaries"] == n_out
    print(f"\none core, CPU time, best of {args.reps} × {args.rounds} rounds (Python {sys.version.split()[0]}, numpy; node {js['node']}):")
    print(f"{'':34s} {'Python':>14s} {'JavaScript':>14s} {'JS / Python':>12s}")
    print(f"{'decode, elevations':34s} {py_el:14,.0f} {js['el_per_s']:14,.0f} {js['el_per_s'] / py_el:11.2f}×")
    print(f"{'decode, elevations + distances':34s} {py_all:14,.0f} {js['el_dist_per_s']:14,.0f} "
          f"{js['el_dist_per_s'] / py_all:11.2f}×")
    print(f"{'JS, one point at a time (viewer)':34s} {'':14s} {js['per_point_per_s']:14,.0f}")
    print("(boundaries/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
