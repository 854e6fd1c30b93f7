"""The one exception tree of shadowmatch.

::

    ShadowMatchError
    ├── InputError                 bad user input (values out of range, NaN, malformed files)
    │   ├── GeodesyError           a coordinate outside what a function supports (poles, antimeridian)
    │   ├── ModelError             a 3D city model that cannot be read (names file, feature, problem)
    │   └── ObservationError       a GNSS observation file or JSON epoch that cannot be read
    ├── TileFormatError            a tile payload that cannot be decoded
    │   ├── TruncatedTileError     shorter than its header says
    │   ├── BadMagicError          not a shadowmatch tile
    │   ├── UnsupportedVersionError a version this code does not read (e.g. from the future)
    │   └── ChecksumError          the checksum does not match: the bytes are corrupt
    ├── ArchiveError               an archive that cannot be opened, read or written
    │   ├── ArchiveSourceError     its bytes cannot be fetched from where it is kept (server down, 404,
    │   │                          Range ignored, a truncated answer, the file changed since it was opened)
    │   └── TileNotFoundError      the archive has no such tile
    └── MatchError                 matching cannot produce a fix (no candidates, no satellites)

Every message says what was wrong and what is valid.
"""

from __future__ import annotations

__all__ = [
    "ArchiveError",
    "ArchiveSourceError",
    "BadMagicError",
    "ChecksumError",
    "GeodesyError",
    "InputError",
    "MatchError",
    "ModelError",
    "ObservationError",
    "ShadowMatchError",
    "TileFormatError",
    "TileNotFoundError",
    "TruncatedTileError",
    "UnsupportedVersionError",
]


class ShadowMatchError(Exception):
    """Base of every error raised on purpose by shadowmatch."""


class InputError(ShadowMatchError, ValueError):
    """Bad user input: a value out of range, NaN, a malformed file."""


class GeodesyError(InputError):
    """A coordinate outside what a function supports (poles, antimeridian, out of range)."""


class ModelError(InputError):
    """A 3D city model that cannot be read; the message names the file, the feature and the problem."""


class ObservationError(InputError):
    """A GNSS observation file or JSON epoch that cannot be read."""


class TileFormatError(ShadowMatchError):
    """A tile payload that cannot be decoded."""


class TruncatedTileError(TileFormatError):
    """The payload is shorter than its header says."""


class BadMagicError(TileFormatError):
    """The payload does not start with the shadowmatch tile magic."""


class UnsupportedVersionError(TileFormatError):
    """The payload's format version is not one this code reads."""


class ChecksumError(TileFormatError):
    """The payload's checksum does not match its bytes: it is corrupt."""


class ArchiveError(ShadowMatchError):
    """An archive that cannot be opened, read or written."""


class ArchiveSourceError(ArchiveError):
    """An archive's bytes cannot be fetched from where it is kept: a remote server down or answering an
    error, ignoring ``Range``, answering short, or the file changed since it was opened (its ETag)."""


class TileNotFoundError(ArchiveError, KeyError):
    """The archive holds no tile with that id."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else "tile not found"


class MatchError(ShadowMatchError):
    """Matching cannot produce a fix (no candidates, no usable satellites)."""
