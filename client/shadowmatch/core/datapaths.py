"""Where the real public data lives: ``$SHADOWMATCH_DATA``, else ``../shared/data`` beside the checkout.

One definition for the demo, the tests and the benchmarks (pure stdlib). The folder holds the public
datasets described in its ``SOURCES.md``; nothing in the package needs it to work.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["DATA_ENV", "REPO_ROOT", "find_shared_data", "shared_data_dir"]

DATA_ENV = "SHADOWMATCH_DATA"
"""Environment variable naming the real-data folder."""

REPO_ROOT = Path(__file__).resolve().parents[3]
"""The checkout this module lives in (``client/shadowmatch/core/`` → the repository root)."""


def shared_data_dir() -> Path:
    """``$SHADOWMATCH_DATA`` if set, else ``../shared/data`` beside the checkout (it may not exist)."""
    env = os.environ.get(DATA_ENV)
    return Path(env) if env else REPO_ROOT.parent / "shared" / "data"


def find_shared_data(explicit: Path | None = None) -> Path | None:
    """The first existing real-data folder of: ``explicit``, ``$SHADOWMATCH_DATA``, ``../shared/data``
    from the current folder, ``../shared/data`` beside the checkout; None if none exists."""
    cands: list[Path] = [explicit] if explicit else []
    env = os.environ.get(DATA_ENV)
    if env:
        cands.append(Path(env))
    cands.append(Path.cwd().parent / "shared" / "data")
    cands.append(REPO_ROOT.parent / "shared" / "data")
    for c in cands:
        if c.is_dir():
            return c
    return None
