"""Decompression bombs: tile payloads with a valid header and CRC whose zstd body inflates far beyond the
header's ``raw_len``, for the drills of every decoder (Python, Node, the viewer).

Three kinds (``kind``):

- ``"declared"``: the frame declares its true (huge) content size (python-zstandard allocates it whole);
- ``"undeclared"``: the frame declares no content size;
- ``"lying"``: the frame declares the header's ``raw_len`` but inflates to ``inflated_bytes`` (the declared
  size is patched into the frame header: a decoder that trusts it and not its own bound reads on).
"""

from __future__ import annotations

import struct
import zlib

import zstandard

from shadowmatch.core.tiles.tileformat import HEADER_SIZE, read_header

__all__ = ["KINDS", "make_bomb"]

KINDS = ("declared", "undeclared", "lying")
_CHUNK = 1 << 24


def _zeros_frame(n_bytes: int, declare: bool) -> bytes:
    """One zstd frame of ``n_bytes`` zeros (level 1: about 32 KB per GiB)."""
    c = zstandard.ZstdCompressor(level=1, write_content_size=declare)
    co = c.compressobj(size=n_bytes if declare else -1)
    zeros = bytes(min(_CHUNK, n_bytes))
    parts = []
    left = n_bytes
    while left > 0:
        parts.append(co.compress(zeros[: min(left, len(zeros))]))
        left -= min(left, len(zeros))
    parts.append(co.flush())
    return b"".join(parts)


def _declare(frame: bytes, size: int) -> bytes:
    """The frame with its Frame_Content_Size field (RFC 8878 §3.1.1.1.4, 4 or 8 bytes here) set to ``size``."""
    fhd = frame[4]
    fcs_flag, single = fhd >> 6, (fhd >> 5) & 1
    assert fcs_flag in (2, 3) and not (fhd & 3), "a 4- or 8-byte content size and no dictionary id"
    at = 4 + 1 + (0 if single else 1)
    width = 4 if fcs_flag == 2 else 8
    return frame[:at] + size.to_bytes(width, "little") + frame[at + width :]


def make_bomb(payload: bytes, inflated_bytes: int = 2 << 30, kind: str = "declared") -> bytes:
    """``payload`` (a valid tile) with its body replaced by a frame of ``inflated_bytes`` zeros, the header's
    ``body_len`` and the CRC made to match: everything but the body's inflated size is valid."""
    h = read_header(payload)
    if kind == "declared":
        body = _zeros_frame(inflated_bytes, True)
    elif kind == "undeclared":
        body = _zeros_frame(inflated_bytes, False)
    elif kind == "lying":
        body = _declare(_zeros_frame(inflated_bytes, True), h.raw_len)
    else:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    head = bytearray(payload[:HEADER_SIZE])
    struct.pack_into("<I", head, 44, len(body))
    blob = bytes(head) + body
    return blob + struct.pack("<I", zlib.crc32(blob))
