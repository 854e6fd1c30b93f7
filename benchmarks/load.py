"""Load benchmark of the server on loopback: tile GETs and /v1/match, with nginx as the anchor.

::

    python benchmarks/load.py                 # 10 s per phase
    python benchmarks/load.py --duration 60   # the 60 s soak: RSS printed at start and end

What runs, all on 127.0.0.1, bounded in time:

1. A 2 × 2-tile archive at 1 m spacing (zoom 19, 71 × 71 points, 360 azimuth bins), generated from box
   buildings along a street (``tests/server/conftest.py:make_test_archive``), cached in the temp folder.
2. ``shadowmatch serve`` in a subprocess (``--workers N``, default 2), no access log, on uvicorn and (when the
   ``granian`` package is installed) on granian.
3. nginx (Debian package) serving the same tile payloads as static files from a temp folder, with the
   same worker count, no access log: the anchor, measured in the same run.
4. The load generator in another process: ``wrk`` (Debian package) with a Lua script rotating over the
   tiles / posting the epoch; or, without wrk, a small httpx load generator in a subprocess (its own
   overhead then dominates: compare ratios only).

Phases: tile GETs against nginx and against a bare ASGI app in uvicorn (the Python floor), then for each
server tile GETs, /v1/match with a few connections (closed loop: its capacity) and /v1/match at a fixed
rate (``--match-rate``, default 200 req/s, open loop: latency from when each request was due), all with 30
satellites, 30 m search radius at 1 m spacing (~3,600 candidates over the 4 tiles). Targets on 2 cores: tile
GETs ≥ 50 % of nginx's req/s; /match p99 ≤ 50 ms at 200 req/s; RSS flat; each worker's RSS printed.

This benchmark makes its own data and needs no ``$SHADOWMATCH_DATA``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

from shadowmatch.server.launch import ServerProcess, ServerStartError, free_port, wait_ready
from shadowmatch.server.launch import start_server as launch

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

CENTER_LON_DEG = 114.1720
CENTER_LAT_DEG = 22.2975


def wait_http(url: str, timeout_s: float = 60.0) -> None:
    """Until ``url`` answers with any status below 500 (nginx, the bare uvicorn floor)."""
    wait_ready(url, timeout_s=timeout_s, accept=lambda status: status < 500)


def tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and its children [MiB]."""
    import psutil

    try:
        p = psutil.Process(pid)
        procs = [p, *p.children(recursive=True)]
    except psutil.NoSuchProcess:
        return float("nan")
    total = 0
    for q in procs:
        with contextlib.suppress(psutil.NoSuchProcess):
            total += q.memory_info().rss
    return total / 2**20


def build_archive(cache_dir: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the test fixtures' archives
    from tests.server.conftest import make_test_archive

    path = cache_dir / "bench-1m-2x2-v1.pmtiles"
    if not path.exists():
        t0 = time.perf_counter()
        make_test_archive(path, points_per_side=71, zoom=19, n_az=360, n_tiles_x=2, n_tiles_y=2,
                          center_lon_deg=CENTER_LON_DEG, center_lat_deg=CENTER_LAT_DEG, seed=7,
                          build_id="bench-1m", name="benchmark street, 1 m")
        print(f"built {path.name} in {time.perf_counter() - t0:.1f} s", flush=True)
    return path


def export_static(archive: Path, root: Path, dataset: str) -> list[str]:
    """Write every tile payload to ROOT/v1/datasets/DATASET/tiles/z/x/y; returns the URL paths."""
    from shadowmatch.core.tiles.archive import ArchiveReader

    paths = []
    with ArchiveReader(archive) as r:
        for t, payload in r.iter_payloads():
            rel = f"v1/datasets/{dataset}/tiles/{t.z}/{t.x}/{t.y}"
            f = root / rel
            f.parent.mkdir(parents=True, exist_ok=True)
            f.write_bytes(bytes(payload))
            paths.append("/" + rel)
    for d, _, files in os.walk(root):
        os.chmod(d, 0o755)
        for name in files:
            os.chmod(Path(d) / name, 0o644)
    return paths


def start_nginx(root: Path, work: Path, port: int, workers: int) -> subprocess.Popen[bytes] | None:
    exe = shutil.which("nginx") or ("/usr/sbin/nginx" if Path("/usr/sbin/nginx").exists() else None)
    if exe is None:
        return None
    conf = work / "nginx.conf"
    user = "user root;" if os.geteuid() == 0 else ""
    conf.write_text(textwrap.dedent(f"""
        {user}
        worker_processes {workers};
        daemon off;
        pid {work}/nginx.pid;
        error_log {work}/nginx-error.log warn;
        events {{ worker_connections 1024; }}
        http {{
            access_log off;
            sendfile on;
            tcp_nopush on;
            keepalive_requests 100000;
            client_body_temp_path {work}/body;
            proxy_temp_path {work}/proxy;
            fastcgi_temp_path {work}/fastcgi;
            uwsgi_temp_path {work}/uwsgi;
            scgi_temp_path {work}/scgi;
            default_type application/vnd.shadowmatch.tile;
            server {{
                listen 127.0.0.1:{port};
                root {root};
                location / {{
                    add_header Cache-Control "public, max-age=86400, immutable";
                    etag on;
                }}
            }}
        }}
    """))
    proc = subprocess.Popen([exe, "-c", str(conf), "-p", str(work)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    return proc


def start_server(archive: Path, workers: int, match_threads: int, server: str = "uvicorn") -> ServerProcess:
    """``shadowmatch serve`` of ``archive`` (dataset ``bench``) without the caller's SHADOWMATCH_* settings;
    returns once /readyz answers."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SHADOWMATCH_")}
    env["SHADOWMATCH_MATCH_THREADS"] = str(match_threads)
    return launch({"bench": archive}, env=env, new_session=True, timeout_s=60.0, serve_args=[
        "--workers", str(workers), "--no-access-log", "--log-format", "text", "--server", server])


_FLOOR_APP = r'''
"""The floor: a bare ASGI app in uvicorn serving the same payloads from a dict (no framework at all)."""
import os
from pathlib import Path

ROOT = Path(os.environ["FLOOR_ROOT"])
FILES = {"/" + str(p.relative_to(ROOT)): p.read_bytes() for p in ROOT.rglob("*") if p.is_file()}


async def app(scope, receive, send):
    if scope["type"] != "http":
        return
    body = FILES.get(scope["path"])
    if body is None:
        await send({"type": "http.response.start", "status": 404, "headers": []})
        await send({"type": "http.response.body", "body": b""})
        return
    await send({"type": "http.response.start", "status": 200, "headers": [
        (b"content-type", b"application/vnd.shadowmatch.tile"), (b"content-length", str(len(body)).encode()),
        (b"etag", b'"x"'), (b"cache-control", b"public, max-age=86400, immutable")]})
    await send({"type": "http.response.body", "body": body})
'''


def start_floor(static: Path, work: Path, port: int, workers: int) -> subprocess.Popen[bytes]:
    (work / "floor_app.py").write_text(_FLOOR_APP)
    env = dict(os.environ, FLOOR_ROOT=str(static))
    cmd = [sys.executable, "-m", "uvicorn", "floor_app:app", "--app-dir", str(work), "--host", "127.0.0.1",
           "--port", str(port), "--workers", str(workers), "--no-access-log", "--log-level", "warning",
           "--no-server-header"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def stop(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def epoch_body(bounds: list[float]) -> str:
    """30 satellites, a fix at the archive centre (the corner of the 4 tiles), 30 m search radius."""
    sats = []
    for i in range(30):
        az = (i * 47.0 + 11.0) % 360.0
        el = 8.0 + (i * 13) % 75
        tracked = (i % 4) != 0
        sats.append({"constellation": "GREC"[i % 4], "prn": i + 1, "az_deg": az, "el_deg": el,
                     "cn0_dbhz": 25.0 + (i * 7) % 25 if tracked else None, "tracked": tracked})
    lon = (bounds[0] + bounds[2]) / 2
    lat = (bounds[1] + bounds[3]) / 2
    return json.dumps({
        "dataset": "bench",
        "epoch": {"utc": "2021-05-19T02:30:00Z", "satellites": sats,
                  "fix": {"lat_deg": lat, "lon_deg": lon, "accuracy_m": 15.0}},
        "config": {"radius_m": 30.0},
    })


# --- load generators --------------------------------------------------------------------------------------


def _lua_tiles(paths: list[str]) -> str:
    items = ",".join(json.dumps(p) for p in paths)
    return textwrap.dedent(f"""
        local paths = {{{items}}}
        local i = 0
        request = function()
            i = i + 1
            return wrk.format("GET", paths[(i % #paths) + 1])
        end
    """)


def _lua_post(body: str) -> str:
    return textwrap.dedent(f"""
        wrk.method = "POST"
        wrk.body = {json.dumps(body)}
        wrk.headers["Content-Type"] = "application/json"
        wrk.path = "/v1/match"
    """)


def _ms(text: str) -> float:
    m = re.match(r"([\d.]+)(us|ms|s|m)", text)
    if not m:
        return float("nan")
    v = float(m.group(1))
    return v * {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 60e3}[m.group(2)]


def run_wrk(url: str, script: str, duration_s: int, conns: int, threads: int, work: Path) -> dict[str, Any]:
    f = work / f"wrk-{abs(hash(script))}.lua"
    f.write_text(script)
    cmd = ["wrk", f"-t{threads}", f"-c{conns}", f"-d{duration_s}s", "--latency", "-s", str(f), url]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=duration_s + 60).stdout
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))  # type: ignore[union-attr]
    lat = dict(re.findall(r"^\s+(50|99)%\s+(\S+)", out, flags=re.M))
    non2xx = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    errors = re.search(r"Socket errors:.*", out)
    total = re.search(r"(\d+) requests in", out)
    return {"rps": rps, "p50_ms": _ms(lat.get("50", "")), "p99_ms": _ms(lat.get("99", "")),
            "bad": int(non2xx.group(1)) if non2xx else 0, "errors": errors.group(0) if errors else "",
            "n": int(total.group(1)) if total else 0}


_PY_GEN = r'''
import asyncio, json, sys, time
import httpx
url, mode, payload, duration, conns = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4]), int(sys.argv[5])
paths = json.loads(payload) if mode == "get" else None
lat = []
bad = 0
async def worker(k):
    global bad
    async with httpx.AsyncClient(base_url=url, timeout=30) as c:
        i = k
        end = time.perf_counter() + duration
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            if mode == "get":
                r = await c.get(paths[i % len(paths)])
            else:
                r = await c.post("/v1/match", content=payload, headers={"content-type": "application/json"})
            lat.append(time.perf_counter() - t0)
            bad += r.status_code >= 400
            i += 1
async def main():
    t0 = time.perf_counter()
    await asyncio.gather(*(worker(k) for k in range(conns)))
    return time.perf_counter() - t0
el = asyncio.run(main())
lat.sort()
q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3
print(json.dumps({"rps": len(lat) / el, "p50_ms": q(0.5), "p99_ms": q(0.99), "bad": bad, "errors": "", "n": len(lat)}))
'''


_RATE_GEN = r'''
import asyncio, json, sys, time
from urllib.parse import urlsplit
url, body, rate, duration, conns = sys.argv[1], sys.argv[2], float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
u = urlsplit(url)
data = body.encode()
req = (b"POST /v1/match HTTP/1.1\r\nHost: %s\r\nContent-Type: application/json\r\nContent-Length: %d\r\n\r\n"
       % (u.netloc.encode(), len(data))) + data
lat = []
bad = 0
late = 0
async def read_response(r):
    head = await r.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    n = 0
    for line in head.split(b"\r\n"):
        if line[:15].lower() == b"content-length:":
            n = int(line[15:])
    await r.readexactly(n)
    return status
async def main():
    global late
    q = asyncio.Queue()
    async def worker():
        global bad
        r, w = await asyncio.open_connection(u.hostname, u.port)
        while True:
            due = await q.get()
            if due is None:
                w.close()
                return
            w.write(req)
            status = await read_response(r)
            lat.append(time.perf_counter() - due)  # from when it was due: no coordinated omission
            bad += status >= 400
    tasks = [asyncio.create_task(worker()) for _ in range(conns)]
    t0 = time.perf_counter()
    n = int(rate * duration)
    for i in range(n):
        due = t0 + i / rate
        d = due - time.perf_counter()
        if d > 0:
            await asyncio.sleep(d)
        elif d < -0.005:
            late += 1
        q.put_nowait(due)
    for _ in tasks:
        q.put_nowait(None)
    await asyncio.gather(*tasks)
    return time.perf_counter() - t0
el = asyncio.run(main())
lat.sort()
qq = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))] * 1e3
print(json.dumps({"rps": len(lat) / el, "p50_ms": qq(0.5), "p99_ms": qq(0.99), "bad": bad,
                  "errors": f"{late} sent late" if late else "", "n": len(lat)}))
'''


def run_rate(url: str, body: str, rate_per_s: float, duration_s: int, conns: int = 32) -> dict[str, Any]:
    """POST /v1/match at a fixed rate (open loop: latency counted from when each request was due), from a
    small asyncio generator on plain sockets in its own process (prebuilt request bytes: an HTTP client
    library's own CPU would compete with the server on the 2 cores)."""
    out = subprocess.run([sys.executable, "-c", _RATE_GEN, url, body, str(rate_per_s), str(duration_s), str(conns)],
                         capture_output=True, text=True, timeout=duration_s + 120)
    return json.loads(out.stdout.strip().splitlines()[-1])


def worker_rss_mb(pid: int) -> list[float]:
    """Resident memory of each worker process (the children of ``pid``; the process itself if it has none) [MiB]."""
    import psutil

    try:
        p = psutil.Process(pid)
        kids = p.children(recursive=True) or [p]
        return [q.memory_info().rss / 2**20 for q in kids]
    except psutil.NoSuchProcess:
        return []


def run_py(url: str, mode: str, payload: str, duration_s: int, conns: int) -> dict[str, Any]:
    out = subprocess.run([sys.executable, "-c", _PY_GEN, url, mode, payload, str(duration_s), str(conns)],
                         capture_output=True, text=True, timeout=duration_s + 60)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _default_servers() -> str:
    try:
        import granian  # noqa: F401
    except ImportError:
        return "uvicorn"
    return "uvicorn,granian"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=int, default=10, help="seconds per phase (default 10)")
    ap.add_argument("--workers", type=int, default=2, help="server and nginx worker processes (default 2)")
    ap.add_argument("--servers", default=_default_servers(),
                    help="ASGI servers to run shadowmatch on, comma separated: uvicorn, granian (default: uvicorn, "
                    "and granian when installed)")
    ap.add_argument("--tile-conns", type=int, default=32, help="connections for tile GETs (default 32)")
    ap.add_argument("--match-conns", type=int, default=4, help="connections for /match (default 4)")
    ap.add_argument("--match-threads", type=int, default=2, help="matching threads per worker (default 2)")
    ap.add_argument("--match-rate", type=float, default=200.0,
                    help="/match requests per second of the open-loop phase (default 200; 0: skip it)")
    ap.add_argument("--rounds", type=int, default=1,
                    help="run every phase this many times, interleaved; the best round of each is reported "
                    "(use 2-3 on a shared machine; default 1)")
    ap.add_argument("--generator", choices=["auto", "wrk", "python"], default="auto")
    ap.add_argument("--no-floor", dest="floor", action="store_false",
                    help="skip the bare-uvicorn reference phase (same payloads, no framework)")
    args = ap.parse_args(argv)
    if args.duration < 1 or args.duration > 600:
        ap.error("--duration must be in [1, 600] s")
    if not 1 <= args.rounds <= 10:
        ap.error("--rounds must be in [1, 10]")
    servers = [x.strip() for x in args.servers.split(",") if x.strip()]
    if not servers or any(x not in ("uvicorn", "granian") for x in servers):
        ap.error("--servers takes uvicorn and/or granian")

    use_wrk = args.generator == "wrk" or (args.generator == "auto" and shutil.which("wrk"))
    if args.generator == "wrk" and not shutil.which("wrk"):
        ap.error("wrk not found (apt-get install wrk)")
    cache = Path(tempfile.gettempdir()) / "shadowmatch-bench"
    cache.mkdir(exist_ok=True)
    archive = build_archive(cache)
    from shadowmatch.core.tiles.archive import ArchiveReader

    with ArchiveReader(archive) as r:
        bounds = list(r.metadata["bounds"])
        n_tiles = len(r)
        mean_size = sum(len(p) for _, p in r.iter_payloads()) / n_tiles
    body = epoch_body(bounds)

    import httpx

    results: dict[str, dict[str, Any]] = {}
    rss: dict[str, tuple[float, float]] = {}
    per_worker: dict[str, list[float]] = {}
    procs: dict[str, subprocess.Popen[bytes] | None] = {}
    running: dict[str, ServerProcess] = {}
    with tempfile.TemporaryDirectory(prefix="shadowmatch-load-") as tmp:
        work = Path(tmp)
        os.chmod(work, 0o755)
        static = work / "static"
        paths = export_static(archive, static, "bench")
        ports = {name: free_port() for name in ["nginx", "bare uvicorn"]}
        try:
            procs["nginx"] = start_nginx(static, work, ports["nginx"], args.workers)
            if args.floor:
                procs["bare uvicorn"] = start_floor(static, work, ports["bare uvicorn"], args.workers)
            for name in servers:
                running[name] = start_server(archive, args.workers, args.match_threads, name)
                ports[name] = running[name].port
            fix: dict[str, Any] = {}
            for name in servers:
                url = running[name].url
                check = httpx.post(f"{url}/v1/match", content=body, headers={"content-type": "application/json"},
                                   timeout=30)
                fix = check.json()
                assert check.status_code == 200 and fix["ok"], check.text
                for p in paths:  # warm every worker's decoded-tile cache and the page cache
                    httpx.get(f"{url}{p}")
                for _ in range(20):
                    httpx.post(f"{url}/v1/match", content=body, headers={"content-type": "application/json"},
                               timeout=30)
            for name in ("nginx", "bare uvicorn"):
                proc = procs.get(name)
                if proc is None:
                    continue
                try:
                    wait_http(f"http://127.0.0.1:{ports[name]}{paths[0]}", 30)
                except ServerStartError as exc:
                    err = proc.stderr.read().decode() if proc.stderr and proc.poll() is not None else ""
                    print(f"{name} did not start: {exc} {err}", flush=True)
                    stop(proc)
                    procs[name] = None
            gen = "wrk" if use_wrk else "python (httpx)"
            print(f"archive: {n_tiles} tiles, mean {mean_size / 1024:.1f} KiB; fix: {fix['n_candidates']} "
                  f"candidates, {fix['n_satellites']} satellites; generator: {gen}; {args.duration} s per phase; "
                  f"{args.workers} workers; {os.cpu_count()} CPUs; servers: {', '.join(servers)}", flush=True)

            def load(port: int, mode: str, conns: int, duration_s: int | None = None) -> dict[str, Any]:
                url = f"http://127.0.0.1:{port}"
                d = duration_s or args.duration
                if use_wrk:
                    script = _lua_tiles(paths) if mode == "get" else _lua_post(body)
                    return run_wrk(url, script, d, conns, threads=1, work=work)
                return run_py(url, mode, json.dumps(paths) if mode == "get" else body, d, conns)

            # warm-up under load, so that every worker process has decoded its tiles (a worker's first
            # /match decodes up to 4 tiles, ~50 ms each) before anything is measured
            for name in servers:
                load(ports[name], "post", max(4, 2 * args.workers), 3)
                load(ports[name], "get", args.tile_conns, 2)

            phases: list[tuple[str, str, str]] = []  # (label, process, mode)
            for name in ("nginx", "bare uvicorn"):
                if procs.get(name) is not None:
                    phases.append((f"{name} tiles", name, "get"))
            for name in servers:
                phases += [(f"shadowmatch/{name} tiles", name, "get"), (f"shadowmatch/{name} /match", name, "post")]
                if args.match_rate > 0:
                    phases.append((f"shadowmatch/{name} /match @{args.match_rate:g}/s", name, "rate"))
            start_rss = {name: tree_rss_mb(running[name].proc.pid) for name in servers}
            rounds: dict[str, list[dict[str, Any]]] = {label: [] for label, _, _ in phases}
            for _ in range(args.rounds):
                for label, name, mode in phases:
                    if mode == "rate":
                        rounds[label].append(run_rate(f"http://127.0.0.1:{ports[name]}", body, args.match_rate,
                                                      args.duration))
                        continue
                    conns = args.tile_conns if mode == "get" else args.match_conns
                    rounds[label].append(load(ports[name], mode, conns))
            for label, rs in rounds.items():
                best = (min(rs, key=lambda r: r["p99_ms"]) if "@" in label else max(rs, key=lambda r: r["rps"]))
                best["all_rps"] = [round(r["rps"]) for r in rs]
                results[label] = best
            for name in servers:
                rss[name] = (start_rss[name], tree_rss_mb(running[name].proc.pid))
                per_worker[name] = worker_rss_mb(running[name].proc.pid)
        finally:
            for proc in procs.values():
                stop(proc)
            for sp in running.values():
                sp.stop(timeout_s=20)

    print()
    print(f"best of {args.rounds} round(s) per phase")
    print(f"{'phase':<30}{'conns':>6}{'req/s':>10}{'p50 ms':>9}{'p99 ms':>9}{'requests':>10}{'non-2xx':>9}  rounds")
    for label, r in results.items():
        conns = (32 if "@" in label else args.match_conns) if "/match" in label else args.tile_conns
        print(f"{label:<30}{conns:>6}{r['rps']:>10.0f}{r['p50_ms']:>9.2f}{r['p99_ms']:>9.2f}{r['n']:>10}{r['bad']:>9}"
              f"  {r['all_rps']}" + (f"  {r['errors']}" if r["errors"] else ""))
    print()
    for name in servers:
        tiles = results[f"shadowmatch/{name} tiles"]
        if "bare uvicorn tiles" in results:
            print(f"{name}: tile GETs {tiles['rps'] / results['bare uvicorn tiles']['rps']:.0%} of a bare ASGI app's "
                  "req/s in uvicorn (the Python floor)")
        if "nginx tiles" in results:
            ratio = tiles["rps"] / results["nginx tiles"]["rps"]
            print(f"{name}: tile GETs {ratio:.0%} of nginx's req/s (target ≥ 50 %): {'PASS' if ratio >= 0.5 else 'FAIL'}")
        else:
            print(f"{name}: nginx not available, no anchor for tile GETs (apt-get install nginx-light)")
        m = results[f"shadowmatch/{name} /match"]
        print(f"{name}: /match closed loop ({args.match_conns} connections) {m['rps']:.0f} req/s, p99 {m['p99_ms']:.1f} ms")
        mr = results.get(f"shadowmatch/{name} /match @{args.match_rate:g}/s")
        if mr is not None:
            ok = mr["rps"] >= 0.95 * args.match_rate and mr["p99_ms"] <= 50
            print(f"{name}: /match open loop at {args.match_rate:g} req/s: {mr['rps']:.0f} req/s answered, p99 "
                  f"{mr['p99_ms']:.1f} ms from when due (target p99 ≤ 50 ms at 200 req/s): {'PASS' if ok else 'FAIL'}")
        a, b = rss[name]
        print(f"{name}: server RSS (all processes) start {a:.0f} MiB, end {b:.0f} MiB ({b - a:+.0f} MiB over "
              f"{3 * args.rounds * args.duration} s of its load); per worker "
              + ", ".join(f"{v:.0f}" for v in per_worker.get(name, [])) + " MiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
