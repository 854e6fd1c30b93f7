"""Tiles from an archive read by URL (HTTP range requests to nginx) against the same archive as a local file.

::

    python benchmarks/remote.py                 # 8 s per phase, 2 rounds
    python benchmarks/remote.py --tiles-per-side 2

What runs, all on 127.0.0.1: nginx (Debian's package) serving the archive file with ``Range``; three
``shadowmatch serve`` processes (``--workers 1`` each, so that they compare per process): the archive as a
local file, by URL with the default block cache (32 MiB: the whole archive fits), and by URL with a block
cache of a fifth of the archive (most tile reads fetch). Measured, interleaved in the same run:

1. cold tile latency: every tile once, in a random order, from a freshly started server (the remote one
   pays one range request per block run it has not seen);
2. tile GETs under load (wrk, 16 connections, rotating over every tile): req/s, p50, p99;
3. ``POST /v1/match`` (30 satellites, 20 m) at every tile's centre, once, from a fresh server: the time of
   a match whose tiles are read and decoded first.

Printed with the ratios remote / local. The archive: the 8 × 8 tiles of ``benchmarks/serve_memory.py``
(71 × 71 points × 360 bins, ~39 KiB a tile), cached in the temp folder.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.serve_memory import body_at, build_archive, q  # noqa: E402
from tests.support.nginx import Nginx, nginx_exe  # noqa: E402

from shadowmatch.server.launch import ServerProcess, start_server  # noqa: E402


def serve(location: str, extra_env: dict[str, str]) -> ServerProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env.update(extra_env, SHADOWMATCH_VERIFY="off")
    return start_server({"bench": location}, env=env, new_session=True, timeout_s=120.0,
                        serve_args=["--workers", "1", "--no-access-log", "--log-format", "text"])


def cold_tiles(sp: ServerProcess, paths: list[str]) -> list[float]:
    order = list(paths)
    random.Random(3).shuffle(order)
    out = []
    with httpx.Client(base_url=sp.url, timeout=60) as c:
        for p in order:
            t0 = time.perf_counter()
            r = c.get(p)
            out.append((time.perf_counter() - t0) * 1e3)
            assert r.status_code == 200, r.text
    return out


def cold_matches(sp: ServerProcess, centres: list[tuple[float, float]]) -> list[float]:
    out = []
    with httpx.Client(base_url=sp.url, timeout=60) as c:
        for lon, lat in centres:
            t0 = time.perf_counter()
            r = c.post("/v1/match", content=body_at(lon, lat), headers={"content-type": "application/json"})
            out.append((time.perf_counter() - t0) * 1e3)
            assert r.status_code == 200, r.text
    return out


def wrk_tiles(url: str, paths: list[str], duration_s: int, work: Path) -> dict[str, float]:
    lua = work / "tiles.lua"
    lua.write_text("local paths = {" + ",".join(json.dumps(p) for p in paths) + "}\nlocal i = 0\n"
                   "request = function()\n  i = i + 1\n  return wrk.format('GET', paths[(i % #paths) + 1])\nend\n")
    out = subprocess.run(["wrk", "-t1", "-c16", f"-d{duration_s}s", "--latency", "-s", str(lua), url],
                         capture_output=True, text=True, timeout=duration_s + 60).stdout
    from benchmarks.load import _ms

    lat = dict(re.findall(r"^\s+(50|99)%\s+(\S+)", out, flags=re.M))
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    return {"rps": float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1)),  # type: ignore[union-attr]
            "p50": _ms(lat.get("50", "")), "p99": _ms(lat.get("99", "")), "bad": int(non2xx.group(1)) if non2xx else 0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiles-per-side", type=int, default=8)
    ap.add_argument("--duration", type=int, default=8, help="seconds per loaded phase (default 8)")
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds, best reported (default 2)")
    args = ap.parse_args(argv)
    if nginx_exe() is None or shutil.which("wrk") is None:
        print("needs nginx and wrk (apt-get install nginx-light wrk)")
        return 2
    cache = Path(tempfile.gettempdir()) / "shadowmatch-bench"
    cache.mkdir(exist_ok=True)
    archive = build_archive(cache, args.tiles_per_side)
    from shadowmatch.core.tiles.archive import ArchiveReader

    with ArchiveReader(archive) as r:
        paths = [f"/v1/datasets/bench/tiles/{t.z}/{t.x}/{t.y}" for t in r.tile_ids()]
        centres = []
        for t in r.tile_ids():
            w, s, e, n = r.scheme.tile_bounds(t)
            centres.append(((w + e) / 2, (s + n) / 2))
    size_mb = archive.stat().st_size / 2**20
    small_mb = max(0.1, size_mb / 5)
    results: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory(prefix="shadowmatch-remote-") as tmp:
        work = Path(tmp)
        root = work / "www"
        root.mkdir()
        os.link(archive, root / archive.name) if os.stat(archive).st_dev == os.stat(root).st_dev else shutil.copy(
            archive, root / archive.name)
        with Nginx(root) as ng:
            url = ng.file_url(archive.name)
            setups = {"local file": (str(archive), {}),
                      "URL, 32 MiB cache": (url, {}),
                      f"URL, {small_mb:.1f} MiB cache": (url, {"SHADOWMATCH_REMOTE_CACHE_MB": f"{small_mb:.2f}"})}
            print(f"archive: {len(paths)} tiles, {size_mb:.1f} MiB; nginx on {ng.url}; 1 worker per server; load "
                  f"average {os.getloadavg()[0]:.1f}", flush=True)
            for label, (loc, env) in setups.items():  # cold phases, each from a fresh server
                sp = serve(loc, env)
                try:
                    results[label] = {"cold_tile": cold_tiles(sp, paths)}
                finally:
                    sp.stop()
                sp = serve(loc, env)
                try:
                    results[label]["cold_match"] = cold_matches(sp, centres)
                finally:
                    sp.stop()
            running = {label: serve(loc, env) for label, (loc, env) in setups.items()}
            try:
                for sp in running.values():
                    wrk_tiles(sp.url, paths, 2, work)  # warm-up
                for _ in range(args.rounds):
                    for label, sp in running.items():
                        r = wrk_tiles(sp.url, paths, args.duration, work)
                        best = results[label].get("load")
                        if best is None or r["rps"] > best["rps"]:
                            results[label]["load"] = r
            finally:
                for sp in running.values():
                    sp.stop()
    print()
    print(f"{'archive':<24}{'cold tile p50':>14}{'p99 ms':>8}{'cold match p50':>16}{'p99 ms':>8}"
          f"{'tiles req/s':>13}{'p50 ms':>8}{'p99 ms':>8}{'non-2xx':>9}")
    for label, m in results.items():
        ld = m["load"]
        print(f"{label:<24}{q(m['cold_tile'], 0.5):>14.2f}{q(m['cold_tile'], 0.99):>8.2f}{q(m['cold_match'], 0.5):>16.1f}"
              f"{q(m['cold_match'], 0.99):>8.1f}{ld['rps']:>13.0f}{ld['p50']:>8.2f}{ld['p99']:>8.2f}{ld['bad']:>9}")
    base = results["local file"]
    print()
    for label, m in results.items():
        if label == "local file":
            continue
        print(f"{label}: cold tile p50 {q(m['cold_tile'], 0.5) / q(base['cold_tile'], 0.5):.1f}× local's, cold match "
              f"p50 {q(m['cold_match'], 0.5) / q(base['cold_match'], 0.5):.2f}×, tile throughput under load "
              f"{m['load']['rps'] / base['load']['rps']:.0%} of local's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
