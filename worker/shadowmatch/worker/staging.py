"""The staging area of a build: one content-addressed file per tile result, under any fsspec URL.

A task writes its tile's payload as ``{z}-{x}-{y}.{key}.tile`` (:func:`tile_name`), ``key`` =
:func:`task_key` (a hash of everything the result depends on), so a rerun with other inputs never reuses
a stale result and writing it twice writes the same bytes. Writes are atomic (a temporary name and a
rename locally, one put per object on object stores). :func:`staged_ok` decides whether a staged result
can be reused (resume).
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import tempfile

from shadowmatch.core.errors import ArchiveError, TileFormatError
from shadowmatch.core.tiles.tileformat import verify_tile
from shadowmatch.core.tiles.tiling import TileId

__all__ = ["Staging", "staged_ok", "task_key", "tile_name"]


class Staging:
    """The staging area: one file per tile result under an fsspec URL or a local path."""

    def __init__(self, url: str) -> None:
        import fsspec.core

        self.url = str(url)
        try:
            self.fs, self.root = fsspec.core.url_to_fs(self.url)
            self.local = "file" in (self.fs.protocol if isinstance(self.fs.protocol, tuple) else (self.fs.protocol,))
            self.fs.makedirs(self.root, exist_ok=True)
        except OSError as exc:  # a folder that cannot be made, a server that does not answer (ftp://…)
            raise ArchiveError(f"{_shown(self.url)}: cannot make the staging area ({type(exc).__name__}: "
                               f"{exc.strerror or exc})") from None
        except (ImportError, ValueError) as exc:  # no filesystem for the scheme, a malformed URL
            raise ArchiveError(f"{_shown(self.url)}: not a staging area fsspec can open ({exc})") from None

    def path(self, name: str) -> str:
        return f"{self.root.rstrip('/')}/{name}"

    def write(self, name: str, data: bytes) -> None:
        """Write atomically (temp + rename locally; one put on object stores). Idempotent."""
        target = self.path(name)
        if self.local:
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=self.root)
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                os.replace(tmp, target)
            except OSError as exc:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise _staging_error(self.url, name, exc) from None
            except BaseException:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise
        else:
            try:
                self.fs.pipe_file(target, data)
            except OSError as exc:
                raise _staging_error(self.url, name, exc) from None

    def read(self, name: str) -> bytes | None:
        try:
            if self.local:
                with open(self.path(name), "rb") as f:
                    return f.read()
            return bytes(self.fs.cat_file(self.path(name)))
        except FileNotFoundError:
            return None

    def remove(self) -> None:
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm(self.root, recursive=True)


def _shown(url: str) -> str:
    """A URL without its credentials and query string (which may carry a signature)."""
    if "://" not in url:
        return url
    scheme, _, rest = url.partition("://")
    host, slash, path = rest.partition("/")
    return f"{scheme}://{host.rsplit('@', 1)[-1]}{slash}{path.split('?', 1)[0]}"


def _staging_error(url: str, name: str, exc: OSError) -> ArchiveError:
    """The error for an OS failure while staging a tile result: the build stops, every tile staged so
    far stays valid (writes are atomic) and a rerun resumes from them."""
    why = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        why += " (the disk is full: free space, then run the build again; it resumes from the staged tiles)"
    return ArchiveError(f"{url}: cannot stage tile result {name}: {why}")


def tile_name(tile: TileId, key: str) -> str:
    """The staged file of a tile: ``{z}-{x}-{y}.{key}.tile``."""
    return f"{tile.z}-{tile.x}-{tile.y}.{key}.tile"


def task_key(build_key: str, tile: TileId) -> str:
    """The key of one tile's task: a hash of the build key (everything the tiles depend on) and the tile."""
    return hashlib.sha256(f"{build_key}/{tile}".encode()).hexdigest()[:20]


def staged_ok(payload: bytes | None, tile: TileId) -> bool:
    """Whether a staged payload can be reused: present, and empty (no outdoor point) or a tile payload of
    ``tile`` that passes its header and CRC check."""
    if payload is None:
        return False
    if len(payload) == 0:
        return True
    try:
        verify_tile(payload, expect=tile)
    except TileFormatError:
        return False
    return True
