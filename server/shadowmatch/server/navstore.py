"""Broadcast navigation data held by the server, for phones' raw measurements (``SHADOWMATCH_NAV``,
``shadowmatch serve --nav``).

The store is given RINEX navigation files and directories. Directories are watched: at most every
``SHADOWMATCH_NAV_RESCAN_S`` seconds (checked when navigation data is asked for, so no thread runs) the
store looks for new, changed and removed files, so that an operator (or a cron job) can drop each day's
broadcast file in and the server uses it without a restart. Each file is parsed once; the merged
:class:`~shadowmatch.core.gnss.navdata.Nav` is rebuilt when the set changes. A file in a watched directory that
is not a readable navigation file (a partial download, a README) is left out with a warning and tried
again when it changes; a file named explicitly that cannot be read stops the start-up. Memory stays
bounded: of the directories' files only the newest ``SHADOWMATCH_NAV_MAX_FILES`` (by modification time)
are kept (a daily GPS file holds ~0.3 MiB of tables, a daily multi-GNSS one ~3 MiB).

The validity window of every ephemeris is checked per epoch where the epochs are built
(:func:`shadowmatch.core.obs.rawgnss.ephemeris_gaps`, :func:`shadowmatch.core.gnss.orbits.select_eph`), and the
route answers 422 naming the epochs that no valid ephemeris covers.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from shadowmatch.core.errors import InputError, ObservationError
from shadowmatch.core.gnss.navdata import Nav, merge_navs, read_nav
from shadowmatch.core.obs.observations import gps_millis_to_utc

__all__ = ["NavFile", "NavStore"]

log = logging.getLogger("shadowmatch.server")

_MAX_FILE_BYTES = 64 * 1024 * 1024
"""Files larger than this are not navigation files (a daily multi-GNSS file is ~5 MiB uncompressed)."""


@dataclass(frozen=True)
class NavFile:
    """One navigation file of the store: its name (unique in the store), path, size, modification time
    [ns], systems and ephemeris span (GPS seconds)."""

    name: str
    path: Path
    size_bytes: int
    mtime_ns: int
    systems: str
    first_toe_gps_s: float
    last_toe_gps_s: float

    def summary(self) -> dict[str, object]:
        f = "%Y-%m-%dT%H:%M:%SZ"
        return {
            "name": self.name, "size_bytes": self.size_bytes, "systems": self.systems,
            "first_toe_utc": f"{gps_millis_to_utc(self.first_toe_gps_s * 1000.0):{f}}",
            "last_toe_utc": f"{gps_millis_to_utc(self.last_toe_gps_s * 1000.0):{f}}",
        }


class NavStore:
    """The server's navigation files and their merged :class:`Nav` (see the module docstring).

    ``paths``: files and directories; ``rescan_s``: how often directories are looked at again [s];
    ``max_files``: the most files kept from the directories. Raises :class:`InputError` for a path that does
    not exist or a named file that is not a navigation file.
    """

    def __init__(self, paths: Sequence[str | Path], *, rescan_s: float = 60.0, max_files: int = 64) -> None:
        self.paths = [Path(p) for p in paths]
        self.rescan_s = float(rescan_s)
        self.max_files = int(max_files)
        self._lock = threading.Lock()
        self._parsed: dict[Path, tuple[int, int, Nav | None]] = {}  # path → (mtime_ns, size, nav or None: bad)
        self._files: list[NavFile] = []
        self._nav: Nav | None = None
        self._scanned_at = -1.0e18
        for p in self.paths:
            if not p.exists():
                raise InputError(f"navigation path {p} does not exist (give RINEX navigation files or directories)")
        self._rescan(strict=True)

    @property
    def enabled(self) -> bool:
        """Whether the store was given any path."""
        return bool(self.paths)

    def _candidates(self) -> tuple[list[Path], list[Path]]:
        """(named files, files of the watched directories, newest first and at most ``max_files``)."""
        named = [p for p in self.paths if p.is_file()]
        found: list[tuple[int, Path]] = []
        for d in self.paths:
            if not d.is_dir():
                continue
            try:
                for f in d.iterdir():
                    if f.is_file() and not f.name.startswith("."):
                        found.append((f.stat().st_mtime_ns, f))
            except OSError as exc:
                log.warning("navigation directory %s cannot be listed: %s", d, exc)
        found.sort(key=lambda x: (-x[0], str(x[1])))
        return named, [f for _, f in found[: self.max_files]]

    def _parse(self, p: Path, strict: bool) -> Nav | None:
        try:
            st = p.stat()
        except OSError as exc:
            if strict:
                raise InputError(f"navigation file {p}: {exc}") from None
            return None
        old = self._parsed.get(p)
        if old is not None and old[0] == st.st_mtime_ns and old[1] == st.st_size:
            return old[2]
        nav: Nav | None = None
        try:
            if st.st_size > _MAX_FILE_BYTES:
                raise ObservationError(f"{p}: {st.st_size} bytes is too large for a navigation file")
            nav = read_nav(p)
        except ObservationError as exc:
            if strict:
                raise InputError(f"navigation file {p} cannot be used: {exc}") from None
            log.warning("navigation file %s left out: %s", p, exc)
        self._parsed[p] = (st.st_mtime_ns, st.st_size, nav)
        return nav

    def _rescan(self, strict: bool = False) -> None:
        named, watched = self._candidates()
        files: list[NavFile] = []
        navs: list[Nav] = []
        names: set[str] = set()
        for p in [*named, *watched]:
            nav = self._parse(p, strict=strict and p in named)
            if nav is None:
                continue
            span = nav.toe_span_gps_s()
            if span is None:
                continue
            name = p.name
            k = 2
            while name in names:  # two directories may hold files of one name
                name = f"{p.stem}-{k}{p.suffix}"
                k += 1
            names.add(name)
            st = self._parsed[p]
            files.append(NavFile(name, p, st[1], st[0], "".join(s for s in "GRECJ" if s in nav.systems()),
                                 span[0], span[1]))
            navs.append(nav)
        keep = {f.path for f in files}
        for p in list(self._parsed):
            if p not in keep and p not in watched and p not in named:
                del self._parsed[p]  # removed files are forgotten
        changed = [f.name for f in files] != [f.name for f in self._files] or any(
            a.mtime_ns != b.mtime_ns for a, b in zip(files, self._files, strict=False))
        if changed or self._nav is None:
            self._nav = merge_navs(navs) if navs else None
            if changed:
                log.info("navigation data: %d files, %s", len(files),
                         self._nav.span_text() if self._nav is not None else "none")
        self._files = files
        self._scanned_at = time.monotonic()

    def refresh(self) -> None:
        """Look at the directories again now (new, changed, removed files)."""
        with self._lock:
            self._rescan()

    def _maybe_rescan(self) -> None:
        if self.enabled and time.monotonic() - self._scanned_at >= self.rescan_s:
            self._rescan()

    def nav(self) -> Nav | None:
        """The merged navigation data (None when the store holds none), rescanned if due."""
        with self._lock:
            self._maybe_rescan()
            return self._nav

    def files(self) -> list[NavFile]:
        """The files in use, rescanned if due."""
        with self._lock:
            self._maybe_rescan()
            return list(self._files)

    def file(self, name: str) -> NavFile | None:
        """The file of that name, or None."""
        return next((f for f in self.files() if f.name == name), None)
