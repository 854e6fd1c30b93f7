"""Observation I/O: format detection and the one entry point for every observation reader.

- :func:`detect_format`: the name of the registered reader (:data:`shadowmatch.core.obs.readers.READERS`) whose
  ``sniff`` recognises a file's first bytes (gzip and ``.Z`` decompressed), never its name.
- :func:`read_observations`: reads any mix of files of the registered formats into epochs sorted by time
  (:func:`classify_paths` is its first step). RINEX navigation files among the inputs, or given as ``nav=``,
  are read once into navigation data for the readers that use it (RINEX observation files need it; Android
  logs' ``Raw`` lines become epochs with pseudoranges and our SPP fix with it).
- :func:`write_jsonl` / :func:`read_jsonl`: JSON Lines of ``Epoch`` (:mod:`shadowmatch.core.obs.readers.jsonl`).
"""

from __future__ import annotations

import gzip
import logging
from collections.abc import Sequence
from datetime import date
from pathlib import Path
from typing import Any

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import read_nav, rinex_file_type
from shadowmatch.core.obs.observations import Epoch, ReadStats
from shadowmatch.core.obs.readers import READERS, ReadOptions, readable_formats
from shadowmatch.core.obs.readers.jsonl import read_jsonl, write_jsonl

__all__ = [
    "classify_paths",
    "detect_format",
    "is_navigation_file",
    "read_jsonl",
    "read_observations",
    "write_jsonl",
]

log = logging.getLogger(__name__)

_HEAD_BYTES = 16384


def _head(path: Path) -> bytes:
    try:
        with path.open("rb") as fh:
            raw = fh.read(_HEAD_BYTES)
    except OSError as exc:
        raise ObservationError(f"{path}: cannot read: {exc}") from exc
    if raw[:2] == b"\x1f\x8b":
        try:
            with gzip.open(path, "rb") as gz:
                return gz.read(_HEAD_BYTES)
        except (OSError, EOFError) as exc:
            raise ObservationError(f"{path}: gzip file that cannot be decompressed: {exc}") from exc
    if raw[:2] == b"\x1f\x9d":
        try:
            import unlzw3
            return bytes(unlzw3.unlzw(path.read_bytes()))[:_HEAD_BYTES]
        except ImportError as exc:
            raise ObservationError(f"{path}: Unix-compress (.Z) file: install unlzw3 to read it") from exc
        except Exception as exc:
            raise ObservationError(f"{path}: .Z file that cannot be decompressed: {exc}") from exc
    return raw


def is_navigation_file(path: str | Path) -> bool:
    """True when a file is a RINEX navigation file (by content)."""
    return rinex_file_type(_head(Path(path))) == "nav"


def _detect(p: Path, head: bytes) -> str:
    for name, reader in READERS.items():
        if reader.sniff(head, p):
            return name
    raise ObservationError(
        f"{p}: unrecognised observation format (first bytes {head[:40]!r}); readable formats: {readable_formats()}"
    )


def detect_format(path: str | Path) -> str:
    """The registered reader's name (a key of :data:`~shadowmatch.core.obs.readers.READERS`) for a file, from
    its content. Raises :class:`ObservationError` naming the readable formats when no reader recognises it,
    and for a RINEX navigation file (navigation data, not observations: pass it with the observation files
    or as ``nav=``)."""
    p = Path(path)
    head = _head(p)
    if rinex_file_type(head) == "nav":
        raise ObservationError(f"{p}: a RINEX navigation file, not observations: give it with the observation "
                               "files it belongs to (or as nav=..., CLI: --nav NAVFILE)")
    return _detect(p, head)


def _check_format(format: str | None) -> None:
    if format is not None and format not in READERS:
        raise ObservationError(f"unknown format {format!r}; valid: {', '.join(READERS)}")


def classify_paths(
    paths: str | Path | Sequence[str | Path], format: str | None = None
) -> tuple[list[tuple[Path, str]], list[Path]]:
    """Split input files into observation files with their format (a key of
    :data:`~shadowmatch.core.obs.readers.READERS`) and RINEX navigation files.

    ``format``: force one registered format for every observation file (default: detect each file's format);
    navigation files are recognised by content either way. Raises :class:`ObservationError` for no files,
    missing files, unknown formats and inputs of navigation files only.
    """
    plist = [Path(paths)] if isinstance(paths, str | Path) else [Path(x) for x in paths]
    if not plist:
        raise ObservationError("no input files given")
    _check_format(format)
    kinds: list[tuple[Path, str]] = []
    nav_paths: list[Path] = []
    for p in plist:
        if not p.exists():
            raise ObservationError(f"{p}: no such file")
        if format is None:
            head = _head(p)
            if rinex_file_type(head) == "nav":
                nav_paths.append(p)
            else:
                kinds.append((p, _detect(p, head)))
        else:
            try:
                nav = rinex_file_type(_head(p)) == "nav"
            except ObservationError:
                nav = False  # a forced format's reader says what is wrong with the file
            if nav:
                nav_paths.append(p)
            else:
                kinds.append((p, format))
    if not kinds:
        raise ObservationError("only navigation files given: add an observation file")
    return kinds, nav_paths


def read_observations(
    paths: str | Path | Sequence[str | Path],
    format: str | None = None,
    *,
    nav: Sequence[str | Path] = (),
    date: date | None = None,
    stats: ReadStats | None = None,
    **reader_options: Any,
) -> list[Epoch]:
    """Epochs from any mix of observation files of the registered formats, sorted by time.

    ``format``: force one registered format (:data:`~shadowmatch.core.obs.readers.READERS`) for every
    observation file (default: detect each file's format). ``nav``: RINEX navigation files (navigation files
    among ``paths`` are used too), read once for the readers that use them (RINEX observation files need them;
    Android logs' Raw lines use them). ``date``: the UTC date for NMEA logs without RMC/ZDA. ``reader_options``
    go to the readers that list them in their ``options`` (RINEX: ``opts`` (:class:`SppOptions`),
    ``min_el_deg``, ``include_untracked``, ``solutions``). Counts go to ``stats``.
    """
    known = set().union(*(r.options for r in READERS.values()))
    unknown = sorted(set(reader_options) - known)
    if unknown:
        raise TypeError(f"read_observations() got unknown reader options {unknown}; known: {sorted(known)}")
    kinds, found_nav = classify_paths(paths, format)
    nav_paths = [Path(x) for x in nav] + found_nav
    navdata = read_nav(nav_paths) if nav_paths and any(READERS[k].uses_nav for _, k in kinds) else None
    options = ReadOptions(date=date, nav=navdata, extra=reader_options)
    st = stats if stats is not None else ReadStats()
    out: list[Epoch] = []
    for p, k in kinds:
        fst = ReadStats()
        out.extend(READERS[k].read(p, options, fst))
        log.info("%s (%s): %s", p, k, fst.summary())
        st.merge(fst)
    out.sort(key=lambda e: e.gps_millis or 0.0)
    return out
