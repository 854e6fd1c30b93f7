"""The tile files on disk: where each lives, atomic writes, reads, removal, and the temporary folder.

A tile is written to ``tmp/``, flushed and fsynced, then renamed over its final name (an atomic rename on
one file system) and the folder fsynced; a process killed at any moment leaves the old file or the new
one, plus at worst a stale temporary file that :meth:`TileFiles.sweep_tmp` removes on the next open.
"""

from __future__ import annotations

import contextlib
import os
import re
import time
from pathlib import Path

from shadowmatch.client.errors import CacheError
from shadowmatch.core.tiles.tiling import TileId
from shadowmatch.core.wire import DATASET_ID_PATTERN

__all__ = ["TileFiles", "check_dataset_id"]

_DATASET_RE = re.compile(DATASET_ID_PATTERN)
_TMP_MAX_AGE_S = 3600.0


def check_dataset_id(dataset: str) -> str:
    """``dataset`` after checking it is a valid id (:data:`shadowmatch.core.wire.DATASET_ID_PATTERN`), which
    also makes it a safe folder name."""
    if not isinstance(dataset, str) or not _DATASET_RE.match(dataset) or ".." in dataset:
        raise CacheError(
            f"dataset id {dataset!r} is not valid: use 1-64 letters, digits, '.', '_' or '-', "
            "starting with a letter or digit"
        )
    return dataset


class TileFiles:
    """The payload files under ``root``: ``{dataset}/{z}/{x}/{y}.smt``, and ``tmp/`` for writes in progress."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.tmp = root / "tmp"

    def path_for(self, dataset: str, tile: TileId) -> Path:
        """Where a tile's payload lives."""
        check_dataset_id(dataset)
        z, x, y = (int(v) for v in tile)
        return self.root / dataset / str(z) / str(x) / f"{y}.smt"

    def size_ok(self, dataset: str, tile: TileId, size: int) -> bool:
        """True if the tile's file exists with ``size`` bytes (no read, no verification)."""
        try:
            return self.path_for(dataset, tile).stat().st_size == size
        except OSError:
            return False

    def write(self, dataset: str, t: TileId, payload: bytes) -> None:
        """Write a payload atomically (see the module docstring); :class:`CacheError` if it fails, with no
        trace left."""
        final = self.path_for(dataset, t)
        tmp = self.tmp / f"{dataset}-{t.z}-{t.x}-{t.y}.{os.getpid()}.{os.urandom(4).hex()}"
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as f:
                f.write(payload)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, final)
            _fsync_dir(final.parent)
        except OSError as exc:
            with contextlib.suppress(OSError):
                tmp.unlink()
            raise CacheError(f"cannot write tile {t} to {final}: {exc.strerror or exc}") from None

    def read(self, dataset: str, t: TileId) -> bytes | None:
        """The file's bytes; None if there is no file."""
        p = self.path_for(dataset, t)
        try:
            return p.read_bytes()
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise CacheError(f"cannot read cached tile {p}: {exc.strerror}") from None

    def remove(self, dataset: str, t: TileId) -> None:
        """Delete the tile's file, if there is one."""
        with contextlib.suppress(FileNotFoundError):
            self.path_for(dataset, t).unlink()

    def sweep_tmp(self) -> None:
        """Create ``tmp/`` if needed and delete temporary files older than an hour (left by killed writers)."""
        self.tmp.mkdir(parents=True, exist_ok=True)
        now = time.time()
        for p in self.tmp.iterdir():
            with contextlib.suppress(OSError):
                if now - p.stat().st_mtime > _TMP_MAX_AGE_S:
                    p.unlink()


def _fsync_dir(path: Path) -> None:
    """fsync a directory so a rename in it survives a power cut (a no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)
