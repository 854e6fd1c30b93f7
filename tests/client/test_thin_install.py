"""The thin install: ``pip install shadowmatch`` without extras gives a working client and core, and
none of the server's or worker's heavy dependencies."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import REPO

IGNORE = ("build", "dist", ".git", "*.egg-info", "__pycache__", ".venv", "venv", ".pytest_cache", ".mypy_cache",
          ".ruff_cache")


def source_copy(dest: Path) -> Path:
    """A clean copy of the source tree (an in-tree build would leave ``build/`` in the checkout and
    could package stale files from an earlier one)."""
    shutil.copytree(REPO, dest, ignore=shutil.ignore_patterns(*IGNORE))
    return dest


HEAVY = ("fastapi", "uvicorn", "trimesh", "numba", "dask", "matplotlib", "pandas")

CHECK = """
import importlib.util, json, time
t = time.perf_counter()
import shadowmatch.client
import_ms = (time.perf_counter() - t) * 1000
import shadowmatch.core.matching
from shadowmatch.client import Client, AsyncClient, TileCache
heavy = {name: importlib.util.find_spec(name) is not None for name in %r}
print(json.dumps({"import_ms": import_ms, "heavy": heavy}))
"""


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_thin_install_has_no_heavy_dependencies(tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    src = source_copy(tmp_path / "src")
    r = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", str(src)],
                       capture_output=True, text=True, timeout=840)
    assert r.returncode == 0, f"pip install failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    out = subprocess.run([str(py), "-c", CHECK % (HEAVY,)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert out.returncode == 0, out.stderr
    import json

    res = json.loads(out.stdout.strip().splitlines()[-1])
    present = [k for k, v in res["heavy"].items() if v]
    assert not present, f"the thin install pulled in {present}"
    # the import budget is checked loosely here (a shared CI machine); benchmarks/client.py reports it
    assert res["import_ms"] < 1500
