"""Observation I/O: JSON Lines of :class:`Epoch`, format detection, and one entry point for every reader.

- :func:`write_jsonl` / :func:`read_jsonl`: one ``Epoch`` as JSON per line (``docs/observations.md``).
- :func:`detect_format`: ``'jsonl'``, ``'nmea'``, ``'android'``, ``'rinex_obs'``, ``'rinex_nav'`` from the
  first bytes of a file (gzip and Hatanaka-compressed RINEX included), never from its name.
- :func:`read_observations`: reads any mix of JSON Lines, NMEA and Android files into epochs sorted by
  time (:func:`classify_paths` and :func:`read_file` are its two steps); with ``nav=`` (RINEX navigation
  files) Android logs' ``Raw`` lines become epochs with pseudoranges and our SPP fix
  (:mod:`shadowmatch.core.obs.rawgnss`). RINEX observation files are read by
  ``shadowmatch.gnss.read_observations`` (distribution ``shadowmatch-tools``), which reads every format,
  RINEX included, with the same two steps.

This module imports only numpy, pydantic and pynmeagps (through the NMEA reader).
"""

from __future__ import annotations

import gzip
import json
import logging
from collections.abc import Iterable, Sequence
from datetime import date
from pathlib import Path
from typing import Literal

from pydantic import ValidationError

from shadowmatch.core.errors import ObservationError
from shadowmatch.core.gnss.navdata import Nav, read_nav
from shadowmatch.core.obs.android import looks_like_android, read_android
from shadowmatch.core.obs.nmea import looks_like_nmea, read_nmea
from shadowmatch.core.obs.observations import Epoch, ReadStats

__all__ = [
    "FORMATS",
    "classify_paths",
    "detect_format",
    "read_file",
    "read_jsonl",
    "read_observations",
    "write_jsonl",
]

log = logging.getLogger(__name__)

Format = Literal["jsonl", "nmea", "android", "rinex", "rinex_obs", "rinex_nav"]
FORMATS: tuple[str, ...] = ("jsonl", "nmea", "android", "rinex")
"""Formats a user may force (``rinex`` means a RINEX observation file)."""

_HEAD_BYTES = 16384


def write_jsonl(epochs: Iterable[Epoch], path: str | Path) -> int:
    """Write epochs as JSON Lines (UTF-8, one ``Epoch`` per line); returns how many were written."""
    n = 0
    p = Path(path)
    with p.open("w", encoding="utf-8", newline="\n") as fh:
        for e in epochs:
            fh.write(e.model_dump_json(exclude_none=False))
            fh.write("\n")
            n += 1
    return n


def read_jsonl(path: str | Path, *, stats: ReadStats | None = None, strict: bool = True) -> list[Epoch]:
    """Epochs from a JSON Lines file. Blank lines are ignored.

    ``strict`` (default): a line that is not a valid ``Epoch`` raises :class:`ObservationError` naming the
    file, line and problem. ``strict=False``: such lines are skipped and counted in ``stats``.
    """
    p = Path(path)
    st = stats if stats is not None else ReadStats()
    out: list[Epoch] = []
    try:
        fh = p.open("r", encoding="utf-8")
    except OSError as exc:
        raise ObservationError(f"{p}: cannot read JSON Lines file: {exc}") from exc
    with fh:
        for ln, line in enumerate(fh, 1):
            st.lines += 1
            if not line.strip():
                continue
            try:
                out.append(Epoch.model_validate_json(line))
                st.records += 1
            except (ValidationError, ValueError) as exc:
                if strict:
                    first = exc.errors()[0] if isinstance(exc, ValidationError) else {"msg": str(exc), "loc": ()}
                    where = ".".join(str(x) for x in first.get("loc", ())) or "line"
                    raise ObservationError(
                        f"{p} line {ln}: not a valid epoch: {where}: {first.get('msg')}"
                    ) from exc
                st.skip("bad_epoch")
    st.epochs += len(out)
    return out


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


def detect_format(path: str | Path) -> str:
    """The format of a file from its content: ``'jsonl'``, ``'nmea'``, ``'android'``, ``'rinex_obs'`` or
    ``'rinex_nav'``. Raises :class:`ObservationError` when it is none of them."""
    p = Path(path)
    head = _head(p)
    # the first non-blank line (blank lines before a RINEX header are tolerated)
    first = next((ln for ln in head.split(b"\n") if ln.strip()), b"")
    if b"RINEX VERSION / TYPE" in first or b"CRINEX VERS" in first:
        if b"CRINEX" in first:
            return "rinex_obs"
        kind = first[20:21].upper()
        if kind == b"O":
            return "rinex_obs"
        if b"METEOROLOGICAL" in first.upper():
            kind = b"meteorological"
        elif kind in (b"N", b"G", b"H", b"L", b"B", b"C", b"E", b"J", b"Q", b"I", b"M") or b"NAV" in first.upper():
            return "rinex_nav"
        raise ObservationError(f"{p}: a RINEX file of type {kind.decode(errors='replace')!r} (meteorological or "
                               "clock?): only observation and navigation files are read")
    stripped = head.lstrip()
    if stripped[:1] == b"{":
        line = stripped.split(b"\n", 1)[0]
        try:
            obj = json.loads(line)
            if isinstance(obj, dict) and "utc" in obj:
                return "jsonl"
        except ValueError:
            pass
    if looks_like_android(head):
        return "android"
    if looks_like_nmea(head):
        return "nmea"
    sample = head[:40]
    raise ObservationError(
        f"{p}: unrecognised observation format (first bytes {sample!r}); valid: JSON Lines epochs, NMEA 0183, "
        "Android GnssLogger text, RINEX 2/3 observation (plain, gzip or Hatanaka) with navigation files"
    )


def classify_paths(
    paths: str | Path | Sequence[str | Path], format: str | None = None
) -> tuple[list[tuple[Path, str]], list[Path]]:
    """Split input files into observation files with their format and RINEX navigation files.

    ``format``: force one of :data:`FORMATS` for every path (default: detect each file's format). Raises
    :class:`ObservationError` for no files, missing files, unknown formats and inputs of navigation files only.
    """
    plist = [Path(paths)] if isinstance(paths, str | Path) else [Path(x) for x in paths]
    if not plist:
        raise ObservationError("no input files given")
    if format is not None and format not in FORMATS:
        raise ObservationError(f"unknown format {format!r}; valid: {', '.join(FORMATS)}")
    kinds: list[tuple[Path, str]] = []
    nav_paths: list[Path] = []
    for p in plist:
        if not p.exists():
            raise ObservationError(f"{p}: no such file")
        k = detect_format(p) if format is None else ("rinex_obs" if format == "rinex" else format)
        if k == "rinex_nav":
            nav_paths.append(p)
        else:
            kinds.append((p, k))
    if not kinds:
        raise ObservationError("only navigation files given: add an observation file")
    return kinds, nav_paths


def read_file(path: Path, kind: str, *, date: date | None = None, stats: ReadStats | None = None,
              nav: Nav | None = None) -> list[Epoch]:
    """Epochs from one file of a format the core reads (``'jsonl'``, ``'nmea'``, ``'android'``; with
    ``nav``, an Android log's Raw lines are used, :func:`shadowmatch.core.obs.android.read_android`).

    RINEX observation files need orbits from navigation files: ``shadowmatch.gnss.read_observations``
    (distribution ``shadowmatch-tools``) reads them; here they raise :class:`ObservationError` saying so.
    """
    st = stats if stats is not None else ReadStats()
    if kind == "jsonl":
        return read_jsonl(path, stats=st)
    if kind == "nmea":
        return read_nmea(path, date=date, stats=st)
    if kind == "android":
        return read_android(path, stats=st, nav=nav)
    if kind == "rinex_obs":
        raise ObservationError(
            f"{path}: a RINEX observation file needs satellite orbits from navigation files: read it with "
            "shadowmatch.gnss.read_observations (pip install shadowmatch-tools) or `shadowmatch obs convert "
            "OBS --nav NAV`"
        )
    raise ObservationError(f"{path}: cannot read format {kind!r}")


def read_observations(
    paths: str | Path | Sequence[str | Path],
    format: str | None = None,
    *,
    date: date | None = None,
    stats: ReadStats | None = None,
    nav: Sequence[str | Path] = (),
) -> list[Epoch]:
    """Epochs from any mix of JSON Lines, NMEA and Android GnssLogger files, sorted by time.

    ``format``: force one of :data:`FORMATS` for every path (default: detect each file's format).
    ``date``: the UTC date for NMEA logs without RMC/ZDA. ``nav``: RINEX navigation files (navigation files
    among ``paths`` are used too) for Android logs' Raw lines. Counts go to ``stats``. RINEX observation
    files are read by ``shadowmatch.gnss.read_observations``, which takes the same arguments.
    """
    kinds, found_nav = classify_paths(paths, format)
    nav_paths = [Path(x) for x in nav] + found_nav
    navdata = read_nav(nav_paths) if nav_paths and any(k == "android" for _, k in kinds) else None
    st = stats if stats is not None else ReadStats()
    out: list[Epoch] = []
    for p, k in kinds:
        fst = ReadStats()
        out.extend(read_file(p, k, date=date, stats=fst, nav=navdata))
        log.info("%s (%s): %s", p, k, fst.summary())
        st.merge(fst)
    out.sort(key=lambda e: e.gps_millis or 0.0)
    return out
