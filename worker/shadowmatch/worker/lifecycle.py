"""What keeps a build from leaving things behind or colliding with another: the output's lock, and worker
processes that end with their build.

- :class:`BuildLock`: one build per output. ``OUT.lock`` next to the archive, held with ``flock`` for the
  whole build (the kernel releases it when the holder dies, even by ``kill -9``: no stale lock to clean up) and
  holding who took it (pid, host, start time, command), so a second build says who holds it instead of both
  failing with an ``OSError`` half way and a staging folder left behind.
- :func:`die_with_parent`: in a worker process, end it when the build that started it ends, however it ends
  (Linux's ``PR_SET_PDEATHSIG``, and a thread that watches the parent's pid where that is missing). Before,
  four worker processes of ~100 MB each outlived a ``kill -9`` of ``shadowmatch build`` by minutes.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from types import TracebackType
from typing import IO

from shadowmatch.core.errors import ArchiveError

__all__ = ["BuildLock", "die_with_parent"]

_PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int, *, poll_s: float = 1.0) -> None:
    """End this process (SIGKILL) when the process ``parent_pid`` ends. Call it first thing in a worker."""
    with contextlib.suppress(Exception):  # Linux only; the watcher below covers the rest
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # the parent ended before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="shadowmatch-parent-watch", daemon=True).start()


class BuildLock:
    """``with BuildLock(path_of_the_output):`` — the build of that output, alone (see the module docstring).

    Raises :class:`ArchiveError` naming the holder when another build holds it, or saying why the lock cannot
    be made (a folder that cannot be written: the archive could not be either).
    """

    def __init__(self, out_path: str | os.PathLike[str]) -> None:
        self.out_path = Path(out_path)
        self.path = self.out_path.with_name(self.out_path.name + ".lock")
        self._file: IO[str] | None = None

    def acquire(self) -> BuildLock:
        import fcntl

        for _ in range(5):  # the file may be replaced between open and flock (a holder that just finished)
            try:
                f = open(self.path, "a+", encoding="utf-8")  # held for the whole build
            except OSError as exc:
                raise ArchiveError(f"{self.out_path}: cannot build there ({exc.strerror or exc}: cannot create "
                                   f"{self.path.name} next to it)") from None
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                f.seek(0)
                holder = f.read()
                f.close()
                raise ArchiveError(f"{self.out_path} is being built by another build ({_describe(holder)}); wait "
                                   f"for it to end or stop it: two builds cannot write one archive") from None
            except OSError as exc:
                f.close()
                raise ArchiveError(f"{self.out_path}: cannot lock {self.path} ({exc.strerror or exc})") from None
            try:
                same = os.fstat(f.fileno()).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                f.close()
                continue
            f.seek(0)
            f.truncate()
            f.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                "started": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                                "command": " ".join(sys.argv)[:500]}))
            f.flush()
            self._file = f
            return self
        raise ArchiveError(f"{self.out_path}: cannot lock {self.path}: it keeps being replaced")

    def release(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        with contextlib.suppress(OSError):
            self.path.unlink()  # before the unlock: a build that opens it meanwhile finds a new file, see acquire
        f.close()

    def __enter__(self) -> BuildLock:
        return self.acquire()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.release()


def _describe(holder: str) -> str:
    try:
        h = json.loads(holder)
        return f"pid {h['pid']} on {h['host']}, since {h['started']}: {h['command']}"
    except (ValueError, KeyError, TypeError):
        return "its lock file says nothing more"
