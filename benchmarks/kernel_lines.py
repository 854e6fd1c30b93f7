"""Where the skymask kernel's time goes, line by line: ``perf`` samples of the compiled ``project_points`` (the
kernel point by point, ``group_m=0``),
mapped to the lines of ``worker/kernel.py`` through the debug information of the same machine code.

The kernel is one compiled function (every helper is inlined), so a function-level profile says nothing. This
script compiles it afresh with ``NUMBA_DEBUGINFO=1`` (in a temporary numba cache), runs it on sampled tiles under
``perf record``, writes the compiled object out, disassembles it with line numbers (``objdump -dl``) and counts
the samples per source line and per inlined helper. Needs Linux ``perf`` (``perf_event_paranoid`` ≤ 2 for one's
own processes) and binutils' ``objdump``.

With ``--grouped`` it profiles ``kernel_groups.project_groups`` instead, the kernel the build runs on tiles with
the culls on (real LoD2 models). That kernel inlines ``kernel.py``'s helpers into another module, and numba's line
table then names the caller's file for the helpers' lines, so the two files' lines cannot be told apart. The script
therefore writes one module that holds both files (``kernel.py``, then ``kernel_groups.py`` without its import of
the helpers) into its temporary folder, compiles that, runs the build's ``skymask`` with it, and maps the samples to
that module's lines.

Usage: ``python benchmarks/kernel_lines.py [--model shinjuku] [--tiles 6] [--top 25] [--grouped]``. Models as in
``build_profile.py``. Prints the share of the kernel's samples per helper and the busiest lines.
"""

from __future__ import annotations

import argparse
import bisect
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
KERNEL_PY = REPO / "worker" / "shadowmatch" / "worker" / "kernel.py"
GROUPS_PY = REPO / "worker" / "shadowmatch" / "worker" / "kernel_groups.py"


def combined_source() -> str:
    """``kernel.py`` and ``kernel_groups.py`` as one module (the latter's import of the former's helpers dropped)."""
    groups = GROUPS_PY.read_text()
    i = groups.index("from shadowmatch.worker.kernel import (")
    j = groups.index(")\n", i) + 2
    return KERNEL_PY.read_text() + "\n\n" + groups[j:].replace('__all__ = ["NARROW_BINS", "project_groups"]', "")


def run_child(model: str, n_tiles: int, out: Path, grouped: bool) -> None:
    """Inside ``perf record``: the kernel on the sampled tiles; its address and object file into ``out``."""
    import warnings

    warnings.filterwarnings("ignore", message="Could not find source")  # numba's own helpers, with debug info
    sys.path.insert(0, str(REPO / "benchmarks"))
    from build_profile import load, sample_tiles
    from shadowmatch.worker import kernel
    from shadowmatch.worker.edgesets import model_edges
    from shadowmatch.worker.grid import Footprints, edges_to_ecef, plan_tiles, tile_edges, tile_points
    from shadowmatch.worker.skymask import skymask

    m = load(model)
    if m is None:
        raise SystemExit(f"{model}: its data is missing (SHADOWMATCH_DATA)")
    fps = Footprints(m)
    scheme, tiles = plan_tiles(m, 1.0, footprints=fps)
    ecef = edges_to_ecef(model_edges(m), m.origin_lat_deg, m.origin_lon_deg)
    work = []
    for t in sample_tiles(tiles, n_tiles):
        tp = tile_points(m, scheme, t, footprints=fps)
        o = tp.outdoor
        if o.any():
            work.append((tp.east_m[o], tp.north_m[o], tp.z_m[o],
                         tile_edges(ecef, scheme, t, tp.east_m[o], tp.north_m[o], tp.z_m[o])))
    if grouped:  # the build's kernel, from the one module that holds both files (module docstring)
        import importlib.util

        import shadowmatch.worker.skymask as skm

        spec = importlib.util.spec_from_file_location("combined_kernel", out / "combined_kernel.py")
        assert spec is not None and spec.loader is not None
        combined = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(combined)
        skm.project_groups = combined.project_groups
        opts: dict = {}
        fn = combined.project_groups
    else:  # point by point (group_m=0)
        opts = {"tile_cull": False, "group_m": 0.0}
        fn = kernel.project_points
    skymask(*work[0], 360, values=False, bins=False, **opts)  # compile
    cres = next(iter(fn.overloads.values()))
    addr = cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)
    (out / "kernel.o").write_bytes(cres.library._get_compiled_object())  # the machine code that runs
    (out / "addr").write_text(f"{addr:x} {cres.fndesc.llvm_func_name}\n")
    for px, py, pz, es in work:  # the profiled part
        skymask(px, py, pz, es, 360, values=False, bins=False, **opts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="shinjuku")
    ap.add_argument("--tiles", type=int, default=6)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--grouped", action="store_true",
                    help="profile the grouped kernel (kernel_groups.project_groups: the build's, culls on)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        run_child(a.model, a.tiles, Path(a.child), a.grouped)
        return 0
    for tool in ("perf", "objdump"):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} is not installed (Debian: linux-perf, binutils)")
    source = combined_source() if a.grouped else KERNEL_PY.read_text()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        if a.grouped:
            (d / "combined_kernel.py").write_text(source)
        env = dict(os.environ, NUMBA_DEBUGINFO="1", NUMBA_CACHE_DIR=str(d / "cache"), OPENBLAS_NUM_THREADS="1")
        subprocess.run(["perf", "record", "-q", "-o", str(d / "perf.data"), sys.executable, __file__, "--model",
                        a.model, "--tiles", str(a.tiles), "--child", str(d)] + (["--grouped"] if a.grouped else []),
                       env=env, check=True)
        base_hex, name = (d / "addr").read_text().split()
        ips = subprocess.run(["perf", "script", "-i", str(d / "perf.data"), "-F", "ip"], capture_output=True,
                             text=True, check=True).stdout.split()
        syms = subprocess.run(["objdump", "-t", str(d / "kernel.o")], capture_output=True, text=True,
                              check=True).stdout
        size = next(int(ln.split()[4], 16) for ln in syms.splitlines() if " F " in ln and ln.endswith(name))
        dis = subprocess.run(["objdump", "-dl", "--no-show-raw-insn", str(d / "kernel.o")], capture_output=True,
                             text=True, check=True).stdout
    base = int(base_hex, 16)
    offs = [int(ip, 16) - base for ip in ips]
    offs = [o for o in offs if 0 <= o < size]
    line_at: dict[int, int | None] = {}
    cur: int | None = None
    for ln in dis.splitlines():
        m = re.match(r"^(/\S+):(\d+)", ln)
        if m:
            mapped = "combined_kernel.py" if a.grouped else "worker/kernel.py"
            cur = int(m.group(2)) if m.group(1).endswith(mapped) else None
            continue
        m = re.match(r"^\s+([0-9a-f]+):", ln)
        if m:
            line_at[int(m.group(1), 16)] = cur
    addrs = sorted(line_at)
    per_line = collections.Counter(line_at[addrs[max(0, bisect.bisect_right(addrs, o) - 1)]] for o in offs)
    src = source.splitlines()
    defs = [(i, m.group(1)) for i, s in enumerate(src, 1) if (m := re.match(r"def (\w+)", s))]
    starts = [i for i, _ in defs]

    def helper(line: int | None) -> str:
        return "(other)" if line is None else defs[max(0, bisect.bisect_right(starts, line) - 1)][1]

    n = len(offs)
    if not n:
        raise SystemExit("no samples landed in the kernel")
    print(f"kernel_lines: {a.model}, {a.tiles} sampled tiles, {n} samples in {'project_groups' if a.grouped else 'project_points'} "
          f"({len(ips)} in the whole process)")
    per_helper = collections.Counter()
    for line, v in per_line.items():
        per_helper[helper(line)] += v
    for h, v in per_helper.most_common():
        print(f"  {100 * v / n:5.1f} %  {h}")
    print("busiest lines:")
    for line, v in per_line.most_common(a.top):
        text = src[line - 1].strip()[:90] if line else "(no line)"
        print(f"  {100 * v / n:5.1f} %  {line or 0:4d}  {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
