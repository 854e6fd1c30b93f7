"""A real full disk for fault drills: a small tmpfs mounted for the test (root, as on the development
machines and CI; the test skips, saying why, where mounting is not allowed). A file-size rlimit is no
stand-in: it limits each file, and tiles are small files."""

from __future__ import annotations

import contextlib
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

__all__ = ["small_disk"]


@contextlib.contextmanager
def small_disk(path: Path, size_bytes: int) -> Iterator[Callable[[int], None]]:
    """A tmpfs of ``size_bytes`` at ``path``; yields ``resize(n_bytes)``. Skips where mounting fails."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size_bytes}", "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()})")

    def resize(n: int) -> None:
        subprocess.run(["mount", "-o", f"remount,size={n}", str(path)], check=True, capture_output=True)

    try:
        yield resize
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)
