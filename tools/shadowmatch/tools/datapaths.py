"""Where the real public data lives: ``$SHADOWMATCH_DATA``, else a ``shared/data`` folder beside the
current folder or one of its parents (a checkout's ``../shared/data``).

One definition for the demo and the benchmarks (pure stdlib). Nothing here depends on where this module
is installed: inside a wheel there is no checkout to look beside. The folder holds public datasets
(described in its ``SOURCES.md``); nothing in the package needs it to work.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["DATA_ENV", "find_shared_data", "shared_data_dir"]

DATA_ENV = "SHADOWMATCH_DATA"
"""Environment variable naming the real-data folder."""


def _beside(start: Path) -> list[Path]:
    """``shared/data`` beside ``start`` and beside each of its parents, nearest first."""
    start = start.resolve()
    return [d.parent / "shared" / "data" for d in (start, *start.parents) if d.parent != d]


def find_shared_data(explicit: Path | None = None, *, start: Path | None = None) -> Path | None:
    """The first existing real-data folder of: ``explicit``, ``$SHADOWMATCH_DATA``, then ``shared/data``
    beside ``start`` (default: the current folder) or one of its parents; None if there is none."""
    cands: list[Path] = [explicit] if explicit else []
    env = os.environ.get(DATA_ENV)
    if env:
        cands.append(Path(env))
    cands.extend(_beside(start or Path.cwd()))
    for c in cands:
        if c.is_dir():
            return c
    return None


def shared_data_dir(start: Path | None = None) -> Path:
    """``$SHADOWMATCH_DATA`` if set, else the folder :func:`find_shared_data` finds from ``start``, else
    ``../shared/data`` of ``start`` (which then does not exist: callers skip cleanly)."""
    env = os.environ.get(DATA_ENV)
    if env:
        return Path(env)
    found = find_shared_data(start=start)
    return found if found is not None else (start or Path.cwd()).resolve().parent / "shared" / "data"
