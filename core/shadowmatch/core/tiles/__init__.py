"""The tile stack: Web Mercator addressing and grid points (:mod:`.tiling`), the skymask tile codec
(:mod:`.tileformat`, its boundary geometry :mod:`.edges`), archives (:mod:`.archive`, PMTiles v3) and where their
bytes come from (:mod:`.bytesource`).

::

    from shadowmatch.core.tiles import ArchiveReader, TileId
    with ArchiveReader("city.pmtiles") as a:
        tile = a.get_decoded(TileId(19, 427465, 227837))

The names below are imported on first use (the package imports none of its modules by itself: a client that
needs one module does not pay for the others, and no import circle can form through here)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter, TileSource
    from shadowmatch.core.tiles.bytesource import ByteSource, FileSource
    from shadowmatch.core.tiles.tileformat import (
        DecodedTile,
        TileBoundaries,
        decode_tile,
        encode_tile,
        verify_tile,
    )
    from shadowmatch.core.tiles.tiling import TileId, TileScheme

__all__ = ["ArchiveReader", "ArchiveWriter", "ByteSource", "DecodedTile", "FileSource", "TileBoundaries", "TileId", "TileScheme", "TileSource", "decode_tile", "encode_tile", "verify_tile"]


def __getattr__(name: str) -> object:
    """The public names, imported when first asked for."""
    if name in ("ArchiveReader", "ArchiveWriter", "TileSource"):
        from shadowmatch.core.tiles import archive

        return getattr(archive, name)
    if name == "ByteSource" or name == "FileSource":
        from shadowmatch.core.tiles import bytesource

        return getattr(bytesource, name)
    if name == "TileId" or name == "TileScheme":
        from shadowmatch.core.tiles import tiling

        return getattr(tiling, name)
    if name in ("DecodedTile", "TileBoundaries", "decode_tile", "encode_tile", "verify_tile"):
        from shadowmatch.core.tiles import tileformat

        return getattr(tileformat, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
