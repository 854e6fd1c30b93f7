"""Outside tools some tests use (node, the JS packages, the built viewer, Chromium, podman) and how they skip.

A test that needs one calls :func:`need`: without the tool it skips with the reason, unless the tool's name
is in ``$SHADOWMATCH_REQUIRE`` (comma separated; ``.ci/run`` sets ``node,browser,viewer,redis,nginx,gnsslib``; ``.ci/container`` sets ``container``), where a missing
tool is a failure, so CI cannot go green by skipping what it was meant to run.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

__all__ = ["JS_DIR", "REPO", "chromium", "js_installed", "js_read_boundaries", "need", "node", "required"]

REPO = Path(__file__).resolve().parents[2]
JS_DIR = REPO / "js"


def required(what: str) -> bool:
    """Whether ``$SHADOWMATCH_REQUIRE`` names ``what``."""
    return what in {w.strip() for w in os.environ.get("SHADOWMATCH_REQUIRE", "").split(",")}


def need(what: str, ok: bool, reason: str) -> None:
    """Skip (or, if ``$SHADOWMATCH_REQUIRE`` names ``what``, fail) with ``reason`` unless ``ok``."""
    if ok:
        return
    if required(what):
        pytest.fail(f"{reason} (and $SHADOWMATCH_REQUIRE names {what!r})")
    pytest.skip(reason)


def node() -> str | None:
    """The ``node`` executable, or None."""
    return shutil.which("node")


def js_installed() -> bool:
    """Whether ``npm ci`` has run in ``js/`` (the decoder's zstd package is there)."""
    return (JS_DIR / "node_modules" / "fzstd" / "package.json").is_file()


def js_read_boundaries(folder: Path, each: str, timeout_s: float = 300.0) -> dict[str, Any]:
    """Every ``*.smsk`` payload in ``folder`` through the JS decoder's ``readBoundaries`` (the source tree's
    ``js/tileformat``): ``{file name: value}``, the value made by the JS expression ``each`` from ``b`` (the decoded
    boundaries), or ``"TileFormatError"`` where the decoder threw one (any other throw: its name and message).
    Skips (fails where ``$SHADOWMATCH_REQUIRE`` names node) without node or the JS packages."""
    exe = node()
    need("node", exe is not None, "node is not installed (the JS decoder's tests need Node.js ≥ 18)")
    need("node", js_installed(), f"the JS packages are not installed: run `npm ci --prefix {JS_DIR}`")
    assert exe is not None
    script = folder / "read_boundaries.mjs"
    script.write_text(
        f"import {{ readBoundaries, TileFormatError }} from "
        f"{json.dumps((JS_DIR / 'tileformat' / 'src' / 'index.js').as_uri())};\n"
        "import { readFileSync, readdirSync } from 'node:fs';\n"
        "const dir = process.argv[2]; const out = {};\n"
        "for (const f of readdirSync(dir).filter((f) => f.endsWith('.smsk'))) {\n"
        "  try {\n"
        "    const b = readBoundaries(new Uint8Array(readFileSync(dir + '/' + f)));\n"
        f"    out[f] = {each};\n"
        "  } catch (e) { out[f] = e instanceof TileFormatError ? 'TileFormatError' : `${e.name}: ${e.message}`; }\n"
        "}\n"
        "console.log(JSON.stringify(out));\n")
    r = subprocess.run([exe, str(script), str(folder)], capture_output=True, text=True, timeout=timeout_s)
    assert r.returncode == 0, r.stderr[-2000:]
    out: dict[str, Any] = json.loads(r.stdout)
    return out


def chromium() -> str | None:
    """Debian's Chromium (``$CHROMIUM`` to use another binary), or None."""
    env = os.environ.get("CHROMIUM")
    if env:
        return env if Path(env).is_file() else None
    for name in ("chromium", "chromium-browser"):
        exe = shutil.which(name)
        if exe:
            return exe
    return None
