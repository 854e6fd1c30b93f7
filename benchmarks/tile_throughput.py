"""Tile GETs per second of ``shadowmatch serve`` against a bare ASGI app that returns the same bytes, both served
by the same uvicorn, in the same run, interleaved: the price of our stack on the hottest request.

::

    python benchmarks/tile_throughput.py                  # 3 rounds of 5 s per server
    python benchmarks/tile_throughput.py --rounds 5 --duration 10

What runs, on 127.0.0.1: the load benchmark's 2 × 2-tile archive (``benchmarks/load.py``); ``shadowmatch serve``
(uvicorn, one worker, no access log) and the bare app (``load.py``'s floor: the payloads in a dict, the same
``Content-Type``, ``ETag`` and ``Cache-Control``, no framework) in uvicorn with the same worker count; ``wrk``
(Debian package) rotating over the tiles, one thread, ``--conns`` connections. Rounds alternate between the
two servers, so that a busy neighbour on a shared machine slows both alike; the median round of each is
compared. Besides tiles/s, each server's CPU time per request (its processes' user + system time over the
round, divided by the requests answered) is printed: on a shared machine it is the steadier figure. Target:
our overhead ≤ 1.3× (the bare app's tiles/s over ours). With more throughput needed than
one process gives, run more replicas, or the caching proxy of ``docs/deploy.md`` in front.

Needs ``wrk``; makes its own data (no ``$SHADOWMATCH_DATA``).
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.load import (  # noqa: E402 - after the path set-up
    _lua_tiles,
    build_archive,
    export_static,
    run_wrk,
    start_floor,
    start_server,
    stop,
    wait_http,
)

from shadowmatch.server.launch import free_port  # noqa: E402

TARGET_OVERHEAD = 1.3
"""Largest accepted ratio of the bare app's tiles/s to ours."""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=5, help="seconds per round and server (default 5)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds per server, interleaved (default 3)")
    ap.add_argument("--workers", type=int, default=1, help="uvicorn worker processes of each server (default 1)")
    ap.add_argument("--conns", type=int, default=32, help="wrk connections (default 32)")
    args = ap.parse_args(argv)
    if not 1 <= args.duration <= 120 or not 1 <= args.rounds <= 20:
        ap.error("--duration must be in [1, 120] s and --rounds in [1, 20]")
    if shutil.which("wrk") is None:
        ap.error("wrk not found (apt-get install wrk)")
    import httpx
    import psutil
    import uvicorn

    def cpu_s(pid: int) -> float:
        procs = [psutil.Process(pid)]
        procs += procs[0].children(recursive=True)
        return sum(t.user + t.system for t in (p.cpu_times() for p in procs))

    cache = Path(tempfile.gettempdir()) / "shadowmatch-bench"
    cache.mkdir(exist_ok=True)
    archive = build_archive(cache)
    with tempfile.TemporaryDirectory(prefix="shadowmatch-tiles-") as tmp:
        work = Path(tmp)
        static = work / "static"
        paths = export_static(archive, static, "bench")
        port = free_port()
        bare = start_floor(static, work, port, args.workers)
        ours = start_server(archive, args.workers, match_threads=1)
        try:
            wait_http(f"http://127.0.0.1:{port}{paths[0]}", 30)
            urls = {"bare ASGI app": f"http://127.0.0.1:{port}", "shadowmatch": ours.url}
            for p in paths:  # the same bytes from both
                a, b = (httpx.get(u + p) for u in urls.values())
                assert a.status_code == b.status_code == 200 and a.content == b.content, p
            script = _lua_tiles(paths)
            for url in urls.values():  # warm-up
                run_wrk(url, script, 1, args.conns, threads=1, work=work)
            pids = {"bare ASGI app": bare.pid, "shadowmatch": ours.proc.pid}
            rps: dict[str, list[float]] = {name: [] for name in urls}
            cpu_us: dict[str, list[float]] = {name: [] for name in urls}
            for _ in range(args.rounds):
                for name, url in urls.items():
                    c0 = cpu_s(pids[name])
                    r = run_wrk(url, script, args.duration, args.conns, threads=1, work=work)
                    if r["bad"] or r["errors"]:
                        raise SystemExit(f"{name}: {r['bad']} non-2xx answers, {r['errors'] or 'no socket errors'}")
                    rps[name].append(r["rps"])
                    cpu_us[name].append((cpu_s(pids[name]) - c0) / max(1, r["n"]) * 1e6)
        finally:
            stop(bare)
            ours.stop(timeout_s=20)

    print(f"uvicorn {uvicorn.__version__}, {args.workers} worker(s) each, wrk 1 thread × {args.conns} connections, "
          f"{args.rounds} interleaved rounds of {args.duration} s; {len(paths)} tiles; {os.cpu_count()} CPUs")
    for name, values in rps.items():
        print(f"{name:<15} tiles/s median {statistics.median(values):>8.0f}   rounds {[round(v) for v in values]};  "
              f"CPU per request median {statistics.median(cpu_us[name]):.0f} µs, rounds "
              f"{[round(v) for v in cpu_us[name]]}")
    cpu_ratio = statistics.median(cpu_us["shadowmatch"]) / statistics.median(cpu_us["bare ASGI app"])
    print(f"CPU per request: ours {cpu_ratio:.2f}× the bare app's")
    ratio = statistics.median(rps["bare ASGI app"]) / statistics.median(rps["shadowmatch"])
    ok = ratio <= TARGET_OVERHEAD
    print(f"overhead: the bare app serves {ratio:.2f}× our tiles/s (target ≤ {TARGET_OVERHEAD}×): "
          f"{'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
