"""The served datasets: archives opened once (memory-mapped, or by URL through :mod:`shadowmatch.server.remote`),
looked up by id in a dict.

Dataset ids come only from the configuration (file stem or ``id=path``; for a configured *folder*, the stems
of the ``*.pmtiles`` files in it); a request's id is a dict key and is never joined into a path, so no request
can reach a file outside the configured archives.

**Hot reload** (:meth:`DatasetRegistry.reload`, called on ``SIGHUP`` and by :class:`ArchiveWatcher` every
``SHADOWMATCH_RELOAD_INTERVAL_S``): an archive file that was replaced (another inode, size or mtime) is opened
and verified anew and swapped in; a ``*.pmtiles`` file new in a configured folder is added, one gone from it
removed. A replacement that does not open or has corrupt tiles is refused (the old archive goes on being served,
and the failure is logged and counted). Tile ETags are content hashes and TileJSON carries the new ``build_id``,
so every ETag of a replaced archive changes. Replace archives by renaming a finished file over the old one
(``mv``, ``os.replace``): an archive is memory-mapped, and a file truncated and rewritten in place under a
running server can fail its reads. Readers swapped out are closed after :data:`RETIRE_AFTER_S`, when no request
can still be reading them.

A payload read from a remote archive is checked against its CRC (:func:`~shadowmatch.core.tiles.tileformat.
verify_tile`) before it is served, given an ETag or kept: bytes that fail are dropped from the block cache and
fetched once more, and a tile that fails again is a 503 ``archive_unavailable``, never a 200 (a CDN would keep
it a day). Matching reads its tiles through :meth:`Dataset.get_decoded` for the same reason.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import anyio

from shadowmatch.core.errors import ArchiveSourceError, TileFormatError
from shadowmatch.core.tiles.archive import ArchiveReader, etag_of
from shadowmatch.core.tiles.bytesource import FileSource
from shadowmatch.core.tiles.tileformat import DecodedTile, verify_tile
from shadowmatch.core.tiles.tiling import TileId, TileScheme
from shadowmatch.server.errors import BadRequestError, DatasetNotFoundError
from shadowmatch.server.remote import open_source
from shadowmatch.server.settings import AppSettings, ArchiveSpec

__all__ = ["FAILURE_MEMORY_S", "RETIRE_AFTER_S", "ArchiveWatcher", "Dataset", "DatasetRegistry"]

log = logging.getLogger("shadowmatch.server")

_MAX_PROBLEMS = 20
RETIRE_AFTER_S = 120.0
"""A reader replaced by a reload is closed this long after (requests in flight may still read it)."""

StatKey = tuple[int, int, int]


def _stat_key(path: Path) -> StatKey | None:
    """(inode, size, mtime [ns]) of a file, None if it is not there."""
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_ino, st.st_size, st.st_mtime_ns)


FAILURE_MEMORY_S = 1.0
"""How long a remote tile whose read failed answers with that failure again without asking the origin [s]: the
tile route that follows a failed fast path, or a burst of clients, then wait one deadline, not one each."""


@dataclass
class Dataset:
    """One served archive. ``etag(tile)`` is computed once per tile and kept."""

    id: str
    path: Path | str
    reader: ArchiveReader
    verified: bool = False
    n_corrupt: int = 0
    problems: list[str] = field(default_factory=list)
    stat_key: StatKey | None = None
    """The file's (inode, size, mtime) when it was opened (None for a URL): a change means it was replaced."""
    folder: Path | None = None
    """The configured folder it was found in (None: configured by its own path or URL)."""
    _info: dict[TileId, tuple[int, str]] = field(default_factory=dict, repr=False)
    _reported: set[TileId] = field(default_factory=set, repr=False)
    _failed: dict[TileId, tuple[float, str]] = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def metadata(self) -> dict[str, Any]:
        return self.reader.metadata

    @property
    def build_id(self) -> str:
        return str(self.metadata.get("build_id", ""))

    @property
    def is_local(self) -> bool:
        """True for a memory-mapped local file: reading a payload never waits on the network."""
        return isinstance(self.reader.source, FileSource)

    @property
    def where(self) -> str:
        """The archive's path or URL as messages show it (a URL without its secrets)."""
        return self.reader.source.name

    def payload(self, tile: TileId) -> bytes | None:
        """The stored payload, or None when the archive has no such tile (may read the network: not on the
        event loop for a remote archive, see :meth:`payload_nowait`). From a remote archive, checked (see the
        module docstring): :class:`ArchiveSourceError` for bytes that fail twice."""
        if self.is_local:
            return self.reader.get_payload(tile)
        failed = self._failed.get(tile)
        if failed is not None and time.monotonic() - failed[0] < FAILURE_MEMORY_S:
            raise ArchiveSourceError(failed[1])  # the same request's second try (the route after the fast path)
        try:
            return self._remote_payload(tile)
        except ArchiveSourceError as exc:
            if len(self._failed) >= 4096:
                self._failed.clear()
            self._failed[tile] = (time.monotonic(), str(exc))
            raise

    def _remote_payload(self, tile: TileId) -> bytes | None:
        p = self.reader.get_payload(tile)
        if p is None:
            return None
        try:
            verify_tile(p, expect=tile)
            self._checked_ok()
            return p
        except TileFormatError:
            self._forget(tile)  # corrupt on the way or in the cache: once more from the origin
        p = self.reader.get_payload(tile)
        assert p is not None
        try:
            verify_tile(p, expect=tile)
        except TileFormatError as exc:
            self._forget(tile)
            raise self._unavailable(tile, exc) from None
        self._checked_ok()
        return p

    def payload_nowait(self, tile: TileId) -> bytes | bool | None:
        """The payload if it can be had without waiting on the network (a local file, or a remote archive's
        block cache holding it, checked), None when the archive has no such tile, False when it needs a fetch."""
        if self.is_local:
            return self.reader.get_payload(tile)
        span = self.reader.payload_span(tile)
        if span is None:
            return None
        peek = getattr(self.reader.source, "read_cached", None)
        hit = peek(*span) if peek is not None else None
        if hit is None:
            return False
        try:
            verify_tile(hit, expect=tile)
        except TileFormatError:
            return False  # the fetch checks it again, and fetches it anew
        assert isinstance(hit, bytes)
        self._checked_ok()
        return hit

    def _forget(self, tile: TileId) -> None:
        span = self.reader.payload_span(tile)
        forget = getattr(self.reader.source, "forget", None)
        if span is not None and forget is not None:
            forget(*span)

    def _checked_ok(self) -> None:
        health = getattr(self.reader.source, "health", None)
        if health is not None:
            health.ok("corrupt")

    def _unavailable(self, tile: TileId, exc: TileFormatError) -> ArchiveSourceError:
        """The error for a remote tile whose bytes failed their check twice, told to the source's health log."""
        err = ArchiveSourceError(f"dataset {self.id!r}: tile {tile} read from {self.where} is corrupt ({exc}); it is "
                                 "not served")
        health = getattr(self.reader.source, "health", None)
        if health is not None:
            health.failed(str(err), "corrupt")
        return err

    # -- the matcher's tile source ------------------------------------------------------------------
    @property
    def scheme(self) -> TileScheme:
        return self.reader.scheme

    def get_decoded(self, tile: TileId) -> DecodedTile | None:
        """The decoded tile, for the matcher (:class:`~shadowmatch.core.tiles.archive.TileSource`): the archive's LRU,
        with a remote tile that fails its CRC dropped from the block cache and read once more (then an
        :class:`ArchiveSourceError`); a corrupt local tile is logged once and raises its TileFormatError."""
        try:
            return self.reader.get_decoded(tile)
        except TileFormatError as exc:
            if self.is_local:
                if tile not in self._reported:
                    self._reported.add(tile)
                    log.error("dataset %s: tile %s of %s is corrupt: %s", self.id, tile, self.where, exc)
                raise
            self._forget(tile)
        try:
            got = self.reader.get_decoded(tile)
        except TileFormatError as exc:
            self._forget(tile)
            raise self._unavailable(tile, exc) from None
        self._checked_ok()
        return got

    def probe(self) -> str | None:
        """Whether the archive's bytes can be read now: None, or why not (a remote archive is asked for one
        byte past its cache; a local file always can)."""
        probe = getattr(self.reader.source, "probe", None)
        if probe is None:
            return None
        try:
            probe()
        except ArchiveSourceError as exc:
            return str(exc)
        return None

    async def payload_async(self, tile: TileId) -> bytes | None:
        """:meth:`payload` for async code: a fetch from a remote archive runs in a worker thread."""
        p = self.payload_nowait(tile)
        if p is False:
            return await anyio.to_thread.run_sync(self.payload, tile)
        assert p is None or isinstance(p, bytes)
        return p

    def info(self, tile: TileId, payload: bytes | None = None) -> tuple[int, str] | None:
        """(size [bytes], strong ETag (:func:`etag_of`)) of a tile, cached; None when absent."""
        hit = self._info.get(tile)
        if hit is not None:
            return hit
        p = payload if payload is not None else self.payload(tile)
        if p is None:
            return None
        info = (len(p), etag_of(p))
        self._info[tile] = info  # a dict store is atomic under the GIL; recomputing is harmless
        return info

    def etag(self, tile: TileId, payload: bytes | None = None) -> str | None:
        """Strong ETag of a tile, cached; None when absent."""
        i = self.info(tile, payload)
        return None if i is None else i[1]

    def verify(self) -> bool:
        """Check every tile's header and checksum (once; later calls return the result). Also
        computes every ETag. Returns True when no tile is corrupt."""
        with self._lock:
            if self.verified:
                return self.n_corrupt == 0
            n_bad = 0
            problems: list[str] = []
            for tile, payload in self.reader.iter_payloads():
                try:
                    verify_tile(payload, expect=tile)
                except TileFormatError as exc:
                    n_bad += 1
                    if len(problems) < _MAX_PROBLEMS:
                        problems.append(str(exc) if str(tile) in str(exc) else f"tile {tile}: {exc}")
                    continue
                self._info[tile] = (len(payload), etag_of(payload))
            self.n_corrupt = n_bad
            self.problems = problems
            self.verified = True
            if n_bad:
                log.error("dataset %s: %d corrupt tiles in %s", self.id, n_bad, self.where)
            else:
                log.info("dataset %s: %d tiles verified", self.id, len(self.reader))
            return n_bad == 0

    def status(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "n_tiles": len(self.reader),
            "verified": self.verified,
            "n_corrupt": self.n_corrupt,
            "problems": list(self.problems),
        }


class DatasetRegistry:
    """Opens the configured archives; ``get(id)`` looks one up (404 for an unknown id); :meth:`reload` picks up
    replaced, added and removed archives (see the module)."""

    def __init__(self, specs: list[ArchiveSpec], *, cache_tiles: int = 64, settings: AppSettings | None = None) -> None:
        self._by_id: dict[str, Dataset] = {}
        self._cache_tiles = cache_tiles
        self._settings = settings
        self._folders: list[Path] = []
        self._retired: list[tuple[float, ArchiveReader]] = []
        self._reload_lock = threading.Lock()
        self._refused: dict[str, StatKey | None] = {}
        self.generation = 0
        """Incremented by every reload that changed something (caches keyed by dataset id compare it)."""
        self.reloads: dict[str, int] = {"added": 0, "replaced": 0, "removed": 0, "refused": 0}
        try:
            for spec in specs:
                if not spec.is_url and spec.path.is_dir():
                    folder = spec.path.resolve()
                    self._folders.append(folder)
                    for f in sorted(folder.glob("*.pmtiles")):
                        if f.stem in self._by_id:
                            log.warning("%s: dataset id %r is served already; this file is left out", f, f.stem)
                            continue
                        self._by_id[f.stem] = self._dataset(f.stem, f.resolve(), folder)
                    continue
                where: Path | str = spec.location if spec.is_url else spec.path.resolve()
                self._by_id[spec.id] = self._dataset(spec.id, where, None)
        except BaseException:
            self.close()
            raise

    def _dataset(self, ident: str, where: Path | str, folder: Path | None) -> Dataset:
        key = _stat_key(where) if isinstance(where, Path) else None
        return Dataset(ident, where, self._open(where), stat_key=key, folder=folder)

    def _open(self, where: Path | str) -> ArchiveReader:
        st = self._settings
        if st is None:  # no settings: the remote defaults, and no byte budget for decoded tiles
            source, budget = open_source(str(where)), None
        else:
            source = open_source(str(where), block_bytes=st.remote_block_kib * 1024,
                                 cache_bytes=round(st.remote_cache_mb * 2**20), timeout_s=st.remote_timeout_s)
            budget = round(st.cache_mb * 2**20)
        try:
            return ArchiveReader(source, cache_tiles=self._cache_tiles, cache_bytes=budget)
        except BaseException:
            source.close()
            raise

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self._by_id.values())

    def __len__(self) -> int:
        return len(self._by_id)

    def ids(self) -> list[str]:
        return list(self._by_id)

    def readers(self) -> list[tuple[str, ArchiveReader]]:
        return [(d.id, d.reader) for d in self._by_id.values()]

    def find(self, ident: str) -> Dataset | None:
        """The dataset with that id, or None."""
        return self._by_id.get(ident)

    def get(self, ident: str) -> Dataset:
        ds = self._by_id.get(ident)
        if ds is None:
            valid = ", ".join(self._by_id) or "none configured"
            raise DatasetNotFoundError(f"no dataset {ident[:80]!r}; served datasets: {valid}")
        return ds

    def resolve(self, ident: str | None) -> Dataset:
        """The dataset named ``ident``, or the only one served when ``ident`` is None."""
        if ident is not None:
            return self.get(ident)
        if len(self._by_id) == 1:
            return next(iter(self._by_id.values()))
        raise BadRequestError(
            f"name the dataset (?dataset= or the body's 'dataset'); this server serves {len(self._by_id)}: "
            + (", ".join(self._by_id) or "none")
        )

    @property
    def folders(self) -> list[Path]:
        """The configured folders whose ``*.pmtiles`` files are served."""
        return list(self._folders)

    def _candidate(self, ident: str, path: Path, folder: Path | None) -> Dataset | None:
        """A freshly opened (and, with ``verify='startup'``, verified) dataset, or None when it does not open
        or has corrupt tiles (logged once per version of the file)."""
        key = _stat_key(path)
        if self._refused.get(ident) == key:
            return None
        try:
            ds = self._dataset(ident, path, folder)
        except Exception as exc:  # a half-written or foreign file: keep what is served
            log.error("reload: %s (dataset %s) does not open: %s; still serving the previous one", path, ident, exc)
            self._refused[ident] = key
            return None
        if self._settings is None or self._settings.verify == "startup":
            ds.verify()
            if ds.n_corrupt:
                log.error("reload: %s (dataset %s) has %d corrupt tiles; still serving the previous one",
                          path, ident, ds.n_corrupt)
                ds.reader.close()
                self._refused[ident] = key
                return None
        self._refused.pop(ident, None)
        return ds

    def _retire(self, reader: ArchiveReader) -> None:
        self._retired.append((time.monotonic(), reader))

    def _close_retired(self, older_than_s: float = RETIRE_AFTER_S) -> None:
        now = time.monotonic()
        keep = []
        for t, reader in self._retired:
            if now - t >= older_than_s:
                reader.close()
            else:
                keep.append((t, reader))
        self._retired = keep

    def reload(self) -> dict[str, list[str]]:
        """Look at the files again: replaced archives reopened, new files of the configured folders added, files
        gone from them removed. Returns the ids per change (``added``, ``replaced``, ``removed``, ``refused``).
        Thread-safe; requests keep being answered meanwhile (the dict is swapped whole)."""
        with self._reload_lock:
            self._close_retired()
            changes: dict[str, list[str]] = {"added": [], "replaced": [], "removed": [], "refused": []}
            by_id = dict(self._by_id)
            for ds in list(by_id.values()):
                if not isinstance(ds.path, Path):
                    continue  # by URL: nothing to watch
                key = _stat_key(ds.path)
                if key == ds.stat_key:
                    continue
                if key is None:
                    if ds.folder is not None:  # gone from its folder: no longer served
                        del by_id[ds.id]
                        self._retire(ds.reader)
                        changes["removed"].append(ds.id)
                    continue  # a configured file that vanished: the open one goes on being served
                if self._refused.get(ds.id) == key:
                    continue  # refused already (and logged): wait for the next version of the file
                new = self._candidate(ds.id, ds.path, ds.folder)
                if new is None:
                    changes["refused"].append(ds.id)
                    continue
                by_id[ds.id] = new
                self._retire(ds.reader)
                changes["replaced"].append(ds.id)
            for folder in self._folders:
                for f in sorted(folder.glob("*.pmtiles")):
                    if f.stem in by_id or self._refused.get(f.stem, ()) == _stat_key(f):
                        continue
                    new = self._candidate(f.stem, f.resolve(), folder)
                    if new is None:
                        changes["refused"].append(f.stem)
                        continue
                    by_id[f.stem] = new
                    changes["added"].append(f.stem)
            changed = changes["added"] or changes["replaced"] or changes["removed"]
            if changed:
                self._by_id = by_id
                self.generation += 1
                log.info("archives reloaded: %s", "; ".join(f"{k} {', '.join(v)}" for k, v in changes.items() if v))
            for k, v in changes.items():
                self.reloads[k] += len(v)
            return changes

    def reopen(self) -> None:
        """Open again the archives :meth:`close` closed (an app whose lifespan starts a second time, as test
        clients do); verification results are kept."""
        for d in self._by_id.values():
            if d.reader.closed:
                d.reader = self._open(d.path)

    def close(self) -> None:
        for d in self._by_id.values():
            d.reader.close()
        self._close_retired(older_than_s=0.0)


class ArchiveWatcher:
    """Calls :meth:`DatasetRegistry.reload` every ``interval_s`` in a daemon thread (a directory watch by
    polling: it works on every file system, network mounts included, and costs a few ``stat`` calls)."""

    def __init__(self, registry: DatasetRegistry, interval_s: float) -> None:
        self.registry = registry
        self.interval_s = interval_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> ArchiveWatcher:
        if self.interval_s > 0 and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="shadowmatch-archive-watch", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            try:
                self.registry.reload()
            except Exception:  # never let the watch die: log and go on
                log.exception("archive reload failed")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
