"""A made-up observation format for the registry tests: lines ``FAKE <unix seconds>``."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.obs.readers.base import ReadOptions


class FakeReader:
    """A format of the tests: lines ``FAKE <unix seconds>``."""

    name = "fake"
    title = "the test's fake format"
    needs_nav = False
    uses_nav = False
    options: frozenset[str] = frozenset()

    def sniff(self, head: bytes, path: Path) -> bool:
        return head.startswith(b"FAKE ")

    def read(self, path: Path, options: ReadOptions, stats: ReadStats) -> list[Epoch]:
        out = [Epoch(utc=datetime.fromtimestamp(float(ln.split()[1]), tz=UTC), source="fake")
               for ln in path.read_text().splitlines() if ln.strip()]
        stats.epochs += len(out)
        return out
