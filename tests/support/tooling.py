"""Outside tools some tests use (node, the JS packages, the built viewer, Chromium, podman) and how they skip.

A test that needs one calls :func:`need`: without the tool it skips with the reason, unless the tool's name
is in ``$SHADOWMATCH_REQUIRE`` (comma separated; ``.ci/run`` sets ``node,browser,viewer,redis,nginx,gnsslib``; ``.ci/container`` sets ``container``), where a missing
tool is a failure, so CI cannot go green by skipping what it was meant to run.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

__all__ = ["JS_DIR", "REPO", "chromium", "js_installed", "need", "node", "required"]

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
