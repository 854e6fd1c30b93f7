"""The tile stack: Web Mercator addressing and grid points (:mod:`.scheme`), the skymask tile codec
(:mod:`.tileformat`, its boundary geometry :mod:`.edges`), archives (:mod:`.archive`, PMTiles v3) and where their
bytes come from (:mod:`.bytesource`).

::

    from shadowmatch.core.tiles import ArchiveReader, TileId
    with ArchiveReader("city.pmtiles") as a:
        tile = a.get_decoded(TileId(19, 427465, 227837))
"""

from shadowmatch.core.tiles.archive import ArchiveReader, ArchiveWriter, TileSource
from shadowmatch.core.tiles.bytesource import ByteSource, FileSource
from shadowmatch.core.tiles.scheme import TileId, TileScheme
from shadowmatch.core.tiles.tileformat import (
    DecodedTile,
    TileBoundaries,
    decode_tile,
    encode_tile,
    verify_tile,
)

__all__ = [
    "ArchiveReader",
    "ArchiveWriter",
    "ByteSource",
    "DecodedTile",
    "FileSource",
    "TileBoundaries",
    "TileId",
    "TileScheme",
    "TileSource",
    "decode_tile",
    "encode_tile",
    "verify_tile",
]
