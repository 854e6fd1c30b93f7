"""Decompression bombs (a tile with a valid header and CRC whose zstd body inflates to 2 GiB) are refused by
the Python decoder before they are inflated: :func:`verify_tile` refuses what a frame declares, and
:func:`decode_tile` never inflates beyond the header's ``raw_len`` (python-zstandard's one-shot ``decompress``
allocated the frame's declared 2 GiB whatever ``max_output_size`` said: 1.9 GB peak RSS).

Each decode runs in a fresh interpreter that reports its own peak RSS; target ≤ 300 MB. The Node decoder's
drill is ``js/tileformat/test/bombs.test.js`` (run by tests/core/test_vectors.py), the viewer's is in
tests/server/test_viewer.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles.tileformat import decode_tile, verify_tile
from tests.support.bombs import KINDS, make_bomb

VECTORS = Path(__file__).resolve().parents[1] / "vectors"
PEAK_RSS_MB = 300
_PROBE = """
import json, sys
from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles.tileformat import decode_tile
payload = open(sys.argv[1], "rb").read()
try:
    decode_tile(payload)
    err = None
except TileFormatError as exc:
    err = str(exc)
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over an exec, from the (large) pytest process that forked us
peak = [int(ln.split()[1]) / 1024 for ln in open("/proc/self/status") if ln.startswith("VmHWM:")][0]
print(json.dumps({"error": err, "peak_mb": peak}))
"""


@pytest.fixture(scope="module")
def golden() -> bytes:
    return (VECTORS / "street.smsk").read_bytes()


@pytest.mark.parametrize("kind", KINDS)
def test_a_bomb_is_refused_before_it_inflates(golden: bytes, kind: str, tmp_path: Path) -> None:
    bomb = make_bomb(golden, 2 << 30, kind)
    assert len(bomb) < 100_000
    path = tmp_path / "bomb.smsk"
    path.write_bytes(bomb)
    out = subprocess.run([sys.executable, "-c", _PROBE, str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout)
    assert got["error"] is not None, "a bomb decoded"
    assert got["peak_mb"] <= PEAK_RSS_MB, got
    print(f"{kind}: {got['peak_mb']:.0f} MB peak, {got['error']}")


@pytest.mark.parametrize("kind", ["declared", "undeclared"])
def test_verification_refuses_what_the_frame_declares(golden: bytes, kind: str) -> None:
    """The server's start-up check, the client's download check and the archive writer all verify without
    inflating: the frame header says enough."""
    bomb = make_bomb(golden, 64 << 20, kind)
    with pytest.raises(TileFormatError, match="refused before inflating"):
        verify_tile(bomb)


def test_a_frame_lying_about_its_size_fails_on_decoding_within_raw_len(golden: bytes) -> None:
    bomb = make_bomb(golden, 64 << 20, "lying")
    verify_tile(bomb)  # what it declares is right; only inflating shows otherwise
    with pytest.raises(TileFormatError, match="does not decode"):
        decode_tile(bomb)


def test_bytes_after_the_frame_are_refused(golden: bytes) -> None:
    import struct
    import zlib

    from shadowmatch.core.tiles.tileformat import HEADER_SIZE, read_header

    h = read_header(golden)
    body = golden[HEADER_SIZE : HEADER_SIZE + h.body_len] + b"\x00" * 7
    head = bytearray(golden[:HEADER_SIZE])
    struct.pack_into("<I", head, 44, len(body))
    blob = bytes(head) + body
    with pytest.raises(TileFormatError, match="7 bytes after its zstd frame"):
        verify_tile(blob + struct.pack("<I", zlib.crc32(blob)))
