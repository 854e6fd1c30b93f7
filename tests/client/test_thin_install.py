"""The thin install: the client distribution (``client/``, with the core it depends on) in a fresh virtual
environment gives a working client and none of the server's, worker's or tools' heavy dependencies, and
``import shadowmatch.client`` stays within its 300 ms budget (the first ``Client(...)``, which imports httpx, is
measured and printed, not asserted)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO

IGNORE = ("build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".mypy_cache", ".ruff_cache")

HEAVY = ("fastapi", "uvicorn", "trimesh", "numba", "dask", "matplotlib", "scipy", "pandas", "shapely", "pyproj")
IMPORT_BUDGET_MS = 300.0

CHECK = """
import importlib.util, json, subprocess, sys, time
heavy = {name: importlib.util.find_spec(name) is not None for name in %r}
ours = sorted(m.name for m in __import__("pkgutil").iter_modules(__import__("shadowmatch").__path__))
# the import time of a fresh interpreter, best of 7 (a shared machine: the minimum is the cost); and the time
# to construct the first Client after it (httpx is imported then, not with the package)
probe = ("import time; t = time.perf_counter(); import shadowmatch.client; t1 = time.perf_counter(); "
         "shadowmatch.client.Client('http://127.0.0.1:9'); t2 = time.perf_counter(); "
         "print((t1 - t) * 1000, (t2 - t1) * 1000)")
runs = [[float(v) for v in subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                                          check=True).stdout.split()] for _ in range(7)]
ms = min(r[0] for r in runs)
client_ms = min(r[1] for r in runs)
from shadowmatch.client import AsyncClient, Client, TileCache
import shadowmatch.core.matching
print(json.dumps({"import_ms": ms, "client_ms": client_ms, "heavy": heavy, "packages": ours}))
"""


def part_copy(dest: Path, *parts: str) -> list[Path]:
    """Clean copies of the parts' folders (an in-tree build would leave ``build/`` in the checkout)."""
    out = []
    for part in parts:
        shutil.copytree(REPO / part, dest / part, ignore=shutil.ignore_patterns(*IGNORE))
        out.append(dest / part)
    return out


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_thin_install_has_no_heavy_dependencies(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    srcs = part_copy(tmp_path / "src", "core", "client")
    r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", *map(str, srcs)],
                       capture_output=True, text=True, timeout=840)
    assert r.returncode == 0, f"pip install failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    out = subprocess.run([str(py), "-c", CHECK % (HEAVY,)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    present = [k for k, v in res["heavy"].items() if v]
    assert not present, f"the thin install pulled in {present}"
    assert res["packages"] == ["cli", "client", "core"], res["packages"]
    # not asserted, but shown: what the import defers (httpx, imported by the first Client) stays visible
    print(f"import shadowmatch.client: {res['import_ms']:.0f} ms (budget {IMPORT_BUDGET_MS:.0f} ms); "
          f"then the first Client(...): {res['client_ms']:.0f} ms (best of 7)")
    assert res["import_ms"] <= IMPORT_BUDGET_MS, f"import shadowmatch.client took {res['import_ms']:.0f} ms"
    # the command frame of the core is there, with the core's own subcommand only
    cli = subprocess.run([str(venv / "bin" / "shadowmatch"), "--help"], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 0 and "inspect" in cli.stdout and "serve" not in cli.stdout, cli.stdout
