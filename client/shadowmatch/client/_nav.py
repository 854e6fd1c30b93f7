"""Broadcast navigation data on the device: the server's navigation files cached beside the tiles, and
Android raw measurements turned into epochs with them (offline, as the server does).

``Client.download_nav(region)`` (or ``download_region(…, nav=True)``) fetches ``GET /v1/nav`` and every
file it lists that the cache does not hold with the same ETag into ``<cache>/nav/``; an index
(``nav/index.json``) records each file's ETag, size, systems, ephemeris span and the regions it was
fetched for. Each file is verified before it is kept: its ETag, and that it parses as navigation data.
Matching raw measurements on the device (``Client.match(raw_epochs, …)``) merges the cached files and
forms pseudoranges, orbits, corrections and the SPP fix with the shared core
(:func:`shadowmatch.core.obs.rawgnss.raw_epochs_to_epochs`); epochs that no cached ephemeris covers raise
:class:`~shadowmatch.client.errors.MissingNavError` offline, and online the files are fetched first.

The core's GNSS modules are imported on first use (the thin client's import time stays as it was).
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shadowmatch.client.errors import CacheError, IntegrityError

if TYPE_CHECKING:
    from shadowmatch.core.gnss.navdata import Nav
    from shadowmatch.core.obs.observations import Epoch
    from shadowmatch.core.obs.rawgnss import RawEpoch

__all__ = ["NavCache", "NavDownload", "as_raw_epochs", "epochs_from_raw", "is_raw_input", "raw_match_body",
           "uncovered"]

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,254}$")
"""Names of navigation files the cache stores (a server's name with a path separator is refused)."""


@dataclass(frozen=True)
class NavDownload:
    """What a navigation download did: files listed, fetched, bytes fetched, and what the cache covers."""

    n_files: int
    n_fetched: int
    bytes_fetched: int
    coverage: str
    names: tuple[str, ...]


class NavCache:
    """Navigation files under ``root/nav`` with a JSON index (see the module docstring)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.dir = Path(root) / "nav"
        self._index_path = self.dir / "index.json"
        self._parsed: dict[str, tuple[int, int, Nav]] = {}

    def entries(self) -> dict[str, dict[str, Any]]:
        """name → {etag, size_bytes, systems, first_toe_utc, last_toe_utc, regions, fetched_utc}."""
        try:
            data = json.loads(self._index_path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise CacheError(f"the navigation index {self._index_path} cannot be read: {exc}; delete the "
                             f"folder {self.dir} to start afresh") from None
        return {k: v for k, v in data.get("files", {}).items() if isinstance(v, dict)}

    def _write_index(self, entries: dict[str, dict[str, Any]]) -> None:
        tmp = self._index_path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"files": entries}, indent=1, sort_keys=True), encoding="utf-8")
        os.replace(tmp, self._index_path)

    def has(self, name: str, etag: str | None) -> bool:
        """Whether the cache holds ``name`` with this ETag (and the file is there)."""
        e = self.entries().get(name)
        return e is not None and e.get("etag") == etag and (self.dir / name).is_file()

    def put(self, name: str, data: bytes, *, etag: str | None, info: dict[str, Any], region: str | None) -> None:
        """Store one file (verified: it must parse as navigation data) and index it for ``region``."""
        from shadowmatch.core.errors import ObservationError
        from shadowmatch.core.gnss.navdata import nav_from_text

        if not _NAME_RE.match(name):
            raise IntegrityError(f"the server lists a navigation file named {name!r}: not a plain file name")
        try:
            nav_from_text(data, name)
        except ObservationError as exc:
            raise IntegrityError(f"navigation file {name} from the server does not parse: {exc}") from None
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            tmp = self.dir / f".{name}.part"
            tmp.write_bytes(data)
            os.replace(tmp, self.dir / name)
            entries = self.entries()
            old = entries.get(name, {})
            regions = sorted(set(old.get("regions", [])) | ({region} if region else set()))
            entries[name] = {
                "etag": etag, "size_bytes": len(data), "sha256": hashlib.sha256(data).hexdigest(),
                "systems": info.get("systems"), "first_toe_utc": info.get("first_toe_utc"),
                "last_toe_utc": info.get("last_toe_utc"), "regions": regions,
                "fetched_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            }
            self._write_index(entries)
        except OSError as exc:
            raise CacheError(f"cannot write navigation file {name} into {self.dir}: {exc}") from None

    def tag(self, names: Iterable[str], region: str | None) -> None:
        """Record ``region`` for files already cached."""
        if not region:
            return
        entries = self.entries()
        for n in names:
            if n in entries:
                entries[n]["regions"] = sorted(set(entries[n].get("regions", [])) | {region})
        self._write_index(entries)

    def evict(self, region: str | None = None) -> int:
        """Remove the files of ``region`` (every file when None); the bytes freed."""
        entries = self.entries()
        freed = 0
        for name in list(entries):
            regs = set(entries[name].get("regions", []))
            if region is not None:
                regs.discard(region)
                if regs:
                    entries[name]["regions"] = sorted(regs)
                    continue
            try:
                freed += (self.dir / name).stat().st_size
                (self.dir / name).unlink()
            except FileNotFoundError:
                pass
            del entries[name]
            self._parsed.pop(name, None)
        if self.dir.is_dir():
            self._write_index(entries)
        return freed

    def nav(self) -> Nav | None:
        """Every cached file merged (None when none is cached); a file that no longer parses is dropped."""
        from shadowmatch.core.errors import ObservationError
        from shadowmatch.core.gnss.navdata import merge_navs, read_nav

        navs = []
        for name in sorted(self.entries()):
            p = self.dir / name
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            got = self._parsed.get(name)
            if got is None or got[:2] != (st.st_mtime_ns, st.st_size):
                try:
                    got = (st.st_mtime_ns, st.st_size, read_nav(p))
                except ObservationError:
                    continue
                self._parsed[name] = got
            navs.append(got[2])
        return merge_navs(navs) if navs else None


def is_raw_input(epochs: Any) -> bool:
    """Whether ``epochs`` is raw measurements: a :class:`RawEpoch`, a dict with ``clock`` and
    ``measurements``, or a non-empty list of those."""
    if isinstance(epochs, dict):
        return "clock" in epochs and "measurements" in epochs
    if type(epochs).__name__ == "RawEpoch":
        return True
    if isinstance(epochs, list | tuple) and epochs:
        return is_raw_input(epochs[0])
    return False


def as_raw_epochs(epochs: Any) -> tuple[list[RawEpoch], bool]:
    """(raw epochs, whether a single one was given)."""
    from shadowmatch.core.obs.rawgnss import RawEpoch

    if isinstance(epochs, RawEpoch | dict):
        return [epochs if isinstance(epochs, RawEpoch) else RawEpoch.model_validate(epochs)], True
    return [e if isinstance(e, RawEpoch) else RawEpoch.model_validate(e) for e in epochs], False


def uncovered(raw: Sequence[RawEpoch], nav: Nav | None) -> list[datetime]:
    """The UTC times of the raw epochs that ``nav`` leaves without enough valid ephemerides."""
    if nav is None:
        return [e.clock.utc() for e in raw]
    from shadowmatch.core.obs.rawgnss import ephemeris_gaps, raw_table

    return [raw[k].clock.utc() for k, _, _ in ephemeris_gaps(raw_table(raw), nav)]


def epochs_from_raw(raw: Sequence[RawEpoch], nav: Nav) -> list[Epoch]:
    """Epochs for matching (one per raw epoch, as the server makes them)."""
    from shadowmatch.core.obs.rawgnss import raw_epochs_to_epochs

    return raw_epochs_to_epochs(raw, nav, source="device", keep_empty=True)


def raw_match_body(dataset: str | None, raw: Sequence[RawEpoch], overrides: dict[str, Any], *,
                   batch: bool) -> dict[str, Any]:
    """The JSON body of ``POST /v1/match`` (``raw``) or ``/v1/match/batch`` (``raw_epochs``)."""
    from shadowmatch.core.wire import DATASET_ID_PATTERN

    as_json = [json.loads(e.model_dump_json(exclude_none=True)) for e in raw]
    body: dict[str, Any] = {"raw_epochs": as_json} if batch else {"raw": as_json[0]}
    if dataset is not None:
        if not re.match(DATASET_ID_PATTERN, dataset):
            from shadowmatch.core.errors import InputError

            raise InputError(f"dataset id {dataset!r} is not valid (1-64 of A-Z a-z 0-9 _ . -)")
        body["dataset"] = dataset
    if overrides:
        body["config"] = overrides
    return body
