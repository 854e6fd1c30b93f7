"""Where an archive's bytes come from: the :class:`ByteSource` protocol, and :class:`FileSource` (a local file).

The archive reader (:class:`~shadowmatch.core.tiles.archive.ArchiveReader`) reads every byte through
``read(offset, length)``, as protomaps' ``pmtiles`` package does with its ``get_bytes`` function, so the same
reader serves a local file or an archive in object storage. The core does no network I/O: byte sources that
reach the network live outside it (the server's :mod:`shadowmatch.server.remote`: HTTP range requests, fsspec).

A source's contract:

- ``name``: what error messages call it (a path, a URL).
- ``size``: the archive's length [bytes], known once the source is open.
- ``read(offset, length)``: exactly ``length`` bytes from ``offset`` (the caller keeps requests inside
  ``size``), or an :class:`~shadowmatch.core.errors.ArchiveError` saying why not; never fewer bytes.
- ``close()``: release it; a read after that raises :class:`~shadowmatch.core.errors.ArchiveError`.
"""

from __future__ import annotations

import mmap
import os
from pathlib import Path
from typing import Protocol, runtime_checkable

from shadowmatch.core.errors import ArchiveError

__all__ = ["ByteSource", "FileSource"]


@runtime_checkable
class ByteSource(Protocol):
    """Random access to an archive's bytes (see the module docstring for the contract)."""

    @property
    def name(self) -> str: ...

    @property
    def size(self) -> int: ...

    @property
    def closed(self) -> bool: ...

    def read(self, offset: int, length: int) -> bytes: ...

    def close(self) -> None: ...


class FileSource:
    """A local file, memory-mapped (the page cache is shared by every process reading the file)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")
        except OSError as exc:
            raise ArchiveError(f"cannot open archive {self.path}: {exc.strerror}") from None
        try:
            self._map = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        except (ValueError, OSError):
            self._file.close()
            raise ArchiveError(f"{self.path} is empty, not a PMTiles archive") from None

    @property
    def name(self) -> str:
        return str(self.path)

    @property
    def size(self) -> int:
        return len(self._map) if not self._map.closed else 0

    @property
    def closed(self) -> bool:
        return bool(self._map.closed)

    def read(self, offset: int, length: int) -> bytes:
        try:
            return self._map[offset : offset + length]
        except ValueError:  # mmap closed
            raise ArchiveError(f"{self.path}: the archive is closed") from None

    def close(self) -> None:
        try:
            self._map.close()
        finally:
            self._file.close()
