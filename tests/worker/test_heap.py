"""Build processes keep the memory they free (``heap.keep_freed_memory``): an 8 MB array comes from the heap and
stays there when freed, where glibc's defaults map it and hand it back (a page fault per page on the next tile).
Each case runs in a fresh interpreter, so the settings never reach the test process's own malloc."""

from __future__ import annotations

import ctypes
import subprocess
import sys

import pytest

_PROBE = """
import ctypes, sys
import numpy as np
from shadowmatch.worker.heap import keep_freed_memory

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks",
                                                "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
tuned = keep_freed_memory() if sys.argv[1] == "1" else False
a = np.ones(1_000_000)  # 8 MB
mapped = libc.mallinfo2().hblkhd
del a
print(int(tuned), mapped, libc.mallinfo2().fordblks)
"""


def _probe(tuned: bool) -> tuple[bool, int, int]:
    out = subprocess.run([sys.executable, "-c", _PROBE, "1" if tuned else "0"], capture_output=True, text=True,
                         check=True, timeout=120).stdout.split()
    return bool(int(out[0])), int(out[1]), int(out[2])


def _glibc_with_mallinfo2() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    libc = ctypes.CDLL(None)
    return hasattr(libc, "gnu_get_libc_version") and hasattr(libc, "mallinfo2")


@pytest.mark.skipif(not _glibc_with_mallinfo2(), reason="glibc's malloc (2.33 or later) only")
def test_freed_arrays_stay_in_the_heap_after_keep_freed_memory() -> None:
    tuned, mapped, free_after = _probe(True)
    assert tuned
    assert mapped < 8_000_000  # the array came from the heap ...
    assert free_after >= 8_000_000  # ... and its memory stayed there, free, when the array was freed
    untuned, mapped0, _ = _probe(False)
    assert not untuned
    assert mapped0 >= 8_000_000  # glibc's default: an array this size is mapped on its own (and unmapped when freed)


def test_keep_freed_memory_is_harmless_where_it_cannot_apply(monkeypatch: pytest.MonkeyPatch) -> None:
    from shadowmatch.worker import heap

    monkeypatch.setattr(heap.sys, "platform", "darwin")
    assert heap.keep_freed_memory() is False
