"""Progress of a region download: a line on stderr, a user callback, or nothing."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from shadowmatch.core.sizes import mb

__all__ = ["Progress", "ProgressCallback", "mb"]

ProgressCallback = Callable[[int, int, int, int], None]
"""``progress(tiles_done, tiles_total, bytes_done, bytes_total)``, called after every tile."""


class Progress:
    """Progress on stderr (``progress=True``), a user callback, or nothing (``progress=False``)."""

    def __init__(self, progress: bool | ProgressCallback, total_tiles: int, total_bytes: int, label: str) -> None:
        self.cb = progress if callable(progress) else None
        self.show = progress is True
        self.total_tiles, self.total_bytes, self.label = total_tiles, total_bytes, label
        self.done_tiles = self.done_bytes = 0
        self._last = 0.0
        self._tty = sys.stderr.isatty()

    def say(self, text: str) -> None:
        if self.show:
            print(text, file=sys.stderr, flush=True)

    def step(self, n_bytes: int) -> None:
        self.done_tiles += 1
        self.done_bytes += n_bytes
        if self.cb is not None:
            self.cb(self.done_tiles, self.total_tiles, self.done_bytes, self.total_bytes)
        if self.show and self._tty:
            now = time.monotonic()
            if now - self._last > 0.1 or self.done_tiles == self.total_tiles:
                self._last = now
                print(f"\r{self.label}: {self.done_tiles}/{self.total_tiles} tiles, "
                      f"{mb(self.done_bytes)}/{mb(self.total_bytes)}", end="", file=sys.stderr, flush=True)
                if self.done_tiles == self.total_tiles:
                    print(file=sys.stderr, flush=True)


