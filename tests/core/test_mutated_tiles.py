"""Tile bodies with random bytes changed (formats 1, 2 and 3), re-framed with a valid header and checksum: what a
corrupt writer or a broken store could produce. Every decoder decodes them to consistent runs or raises a
TileFormatError, and the JS decoder agrees with Python on each one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zstandard

from shadowmatch.core.errors import TileFormatError
from shadowmatch.core.tiles.tileformat import HEADER_SIZE, _read_boundaries, decode_tile, encode_tile
from tests.support.tooling import js_read_boundaries

from .test_format2 import _tile_with_edges
from .tilesamples import canyon_tile


def _mutated(version: int, seed: int, per_tile: int) -> list[bytes]:
    """``per_tile`` payloads of each of two tiles (a canyon, and one of 300 edges: 2-byte ids) in ``version``, each
    with one to three random bytes of its raw body changed and re-framed (valid header, zstd frame, checksum)."""
    from tests.support.make_vectors import _reencode_raw

    rng = np.random.default_rng(seed)
    out = []
    for tb in (canyon_tile(n_side=8, n_az=72, seed=4, width_m=8.0), _tile_with_edges(300)):
        p = encode_tile(tb, level=3, version=version)
        raw = bytearray(zstandard.ZstdDecompressor().decompress(p[HEADER_SIZE:-4]))
        for _ in range(per_tile):
            m = bytearray(raw)
            for at in rng.integers(0, len(raw), size=int(rng.integers(1, 4))):
                m[at] = int(rng.integers(0, 256))
            out.append(_reencode_raw(p, bytes(m)))
    return out


@pytest.mark.parametrize("version", [1, 2, 3])
@pytest.mark.parametrize("decoder", ["default", "numpy"])
def test_mutated_bodies_decode_or_raise_a_tile_error(decoder: str, version: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Bodies of tiles (formats 1, 2 and 3) with random bytes changed, re-framed with a valid header and checksum (what a
    corrupt writer could produce): every one decodes to consistent runs or raises TileFormatError, on both paths
    (the compiled decoder checks no bounds itself: what reaches it must be in range)."""
    if decoder == "numpy":
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    ok = bad = 0
    for q in _mutated(version, seed=7, per_tile=150):
        try:
            d = decode_tile(q).boundaries
        except TileFormatError:
            bad += 1
            continue
        d.validate()  # whatever decodes is a consistent tile
        ok += 1
    assert bad > 0 and ok + bad == 300


@pytest.mark.parametrize("version", [1, 2, 3])
def test_javascript_decoder_agrees_on_mutated_bodies(version: int, tmp_path: Path) -> None:
    """The same kind of corrupt bodies (formats 1, 2 and 3) as above through the JS decoder: where Python decodes a body, JS
    gives the same runs; where Python raises TileFormatError, JS throws a TileFormatError too (not a TypeError or
    a RangeError, and no hang)."""
    want: dict[str, object] = {}
    for i, q in enumerate(_mutated(version, seed=11, per_tile=100)):
        name = f"m{i}.smsk"
        (tmp_path / name).write_bytes(q)
        try:
            d = _read_boundaries(q)
        except TileFormatError:
            want[name] = "TileFormatError"
            continue
        want[name] = [[int(v) for v in d.run_counts], [int(v) for v in d.run_lengths], [int(v) for v in d.run_edges]]
    got = js_read_boundaries(tmp_path, "[Array.from(b.runCounts), Array.from(b.runLengths), Array.from(b.runEdges)]")
    differ = {f: (got.get(f), w if isinstance(w, str) else "runs") for f, w in want.items() if got.get(f) != w}
    assert not differ, list(differ.items())[:5]
    assert 0 < sum(w == "TileFormatError" for w in want.values()) < len(want)
