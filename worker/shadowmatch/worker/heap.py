"""A build process keeps the memory it frees, instead of handing it back to the kernel after every tile.

A tile's work allocates and frees arrays of a few hundred kB to tens of MB (edges, runs, the kernel's scratch,
the payload). With glibc's defaults, the freed memory at the top of the heap goes back to the kernel once more than
128 kB of it is free (``M_TRIM_THRESHOLD``), and arrays above an adaptive size come from ``mmap``; so the next tile
asks the kernel again, and every page it touches first is a page fault that the kernel zeroes. A whole Shinjuku
build with 2 worker processes took 2.74 million minor faults and 10.1 s of system CPU of its 178 CPU-s.

:func:`keep_freed_memory` sets the two thresholds with ``mallopt``: allocations up to 32 MB (glibc's largest
allowed ``M_MMAP_THRESHOLD`` on 64-bit) come from the heap, and the heap returns free memory only above 64 MB at
its top. A process then holds at most its peak use plus 64 MB; the build calls it in its own worker processes (and
the CLI in its own process), never in a library caller's process. Without glibc (musl, macOS, Windows) it does
nothing.
"""

from __future__ import annotations

import contextlib
import sys

__all__ = ["MMAP_THRESHOLD_B", "TRIM_THRESHOLD_B", "keep_freed_memory"]

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3

MMAP_THRESHOLD_B = 32 * 1024 * 1024
"""Allocations above this come from ``mmap`` (and go back to the kernel when freed)."""
TRIM_THRESHOLD_B = 64 * 1024 * 1024
"""Free memory at the heap's top beyond this goes back to the kernel."""


def keep_freed_memory() -> bool:
    """Set glibc's malloc thresholds for this process as the module docstring says; True if both were set, False
    where the C library is not glibc or refused."""
    if not sys.platform.startswith("linux"):
        return False
    with contextlib.suppress(Exception):
        import ctypes

        libc = ctypes.CDLL(None)
        if not hasattr(libc, "gnu_get_libc_version") or not hasattr(libc, "mallopt"):
            return False  # (musl has mallopt, but ignores these options)
        libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
        ok_mmap = libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_B) == 1
        ok_trim = libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_B) == 1
        return ok_mmap and ok_trim
    return False
