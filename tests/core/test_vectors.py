"""The shared tile-format vectors (tests/vectors/): up to date with their generator, read by the Python
decoder, and read by the JavaScript decoder (``node --test``, when node and ``js/node_modules`` are there)."""

from __future__ import annotations

import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import zstandard

from shadowmatch.core.errors import (
    BadMagicError,
    ChecksumError,
    TileFormatError,
    TruncatedTileError,
    UnsupportedVersionError,
)
from shadowmatch.core.tiles.tileformat import HEADER_SIZE, decode_tile, read_header
from tests.support import make_vectors as mv
from tests.support.tooling import JS_DIR, js_installed, need, node

VECTORS = mv.VECTORS_DIR
MANIFEST = json.loads((VECTORS / "manifest.json").read_text())
TOL = MANIFEST["tolerance"]
ERRORS = {
    "truncated": TruncatedTileError,
    "bad_magic": BadMagicError,
    "unsupported_version": UnsupportedVersionError,
    "checksum": ChecksumError,
    "format": TileFormatError,
}
FLOAT_KEYS = {"el_deg": ("el_deg_abs", 0.0), "dist_m": (None, None), "lon_deg": ("lonlat_deg_abs", 0.0),
              "lat_deg": ("lonlat_deg_abs", 0.0), "east_m": ("position_m_abs", 0.0), "north_m": ("position_m_abs", 0.0)}


def _same_payload(a: bytes, b: bytes) -> bool:
    """Byte-equal, or the same header (but for body_len) and the same uncompressed body: a zstd release that
    compresses the same bytes differently is not a change of the vectors."""
    if a == b:
        return True
    if len(a) < HEADER_SIZE + 4 or len(b) < HEADER_SIZE + 4 or a[:44] != b[:44] or a[48:52] != b[48:52]:
        return False
    try:
        d = zstandard.ZstdDecompressor()
        return bool(d.decompress(a[HEADER_SIZE:-4]) == d.decompress(b[HEADER_SIZE:-4]))
    except zstandard.ZstdError:
        return False


def _close(key: str, got: Any, want: Any) -> None:
    g = np.array([math.inf if v is None else v for v in np.ravel(np.array(got, dtype=object))], dtype=np.float64)
    w = np.array([math.inf if v is None else v for v in np.ravel(np.array(want, dtype=object))], dtype=np.float64)
    assert g.shape == w.shape, key
    assert np.array_equal(np.isinf(g), np.isinf(w)), f"{key}: +inf in different places"
    fin = np.isfinite(w)
    if key == "dist_m":
        np.testing.assert_allclose(g[fin], w[fin], rtol=TOL["dist_m_rel"], atol=0, err_msg=key)
    else:
        np.testing.assert_allclose(g[fin], w[fin], rtol=0, atol=TOL[FLOAT_KEYS[key][0]], err_msg=key)


def _same_contents(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got.keys() == want.keys()
    for k in want:
        if k in FLOAT_KEYS:
            _close(k, got[k], want[k])
        else:
            assert got[k] == want[k], k


def test_vectors_are_what_the_generator_makes_now() -> None:
    """``python -m tests.support.make_vectors`` would write the committed folder (floats within the
    tolerance, zstd bodies compared uncompressed); regenerate with it after a format change."""
    committed = {p.name: p.read_bytes() for p in VECTORS.iterdir() if p.is_file()}
    golden = {g["name"]: committed[g["payload"]] for g in MANIFEST["golden"]}
    fresh = mv.make_vectors(golden_payloads=golden)
    assert set(fresh) == set(committed), "files added or missing: run python -m tests.support.make_vectors"
    for name, data in fresh.items():
        if name.endswith(".smsk"):
            assert _same_payload(data, committed[name]), f"{name} differs: run python -m tests.support.make_vectors"
        elif name == "manifest.json":
            assert json.loads(data) == json.loads(committed[name]), "manifest.json differs"
        else:
            _same_contents(json.loads(data), json.loads(committed[name]))
    # and the encoder still writes the committed golden payloads from the golden arrays
    for name, tb in mv.golden_tiles().items():
        assert _same_payload(mv.encode_golden(name, tb), golden[name]), f"encoding {name} changed"


@pytest.mark.parametrize("decoder", ["default", "numpy"])
@pytest.mark.parametrize("vector", MANIFEST["golden"], ids=lambda g: g["name"])
def test_python_decoder_reads_golden_vector(vector: dict[str, Any], decoder: str,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Both Python paths (the compiled one where numba is installed, and numpy) pass the vectors."""
    if decoder == "numpy":
        monkeypatch.setenv("SHADOWMATCH_DECODER", "numpy")
    payload = (VECTORS / vector["payload"]).read_bytes()
    want = json.loads((VECTORS / vector["expected"]).read_text())
    _same_contents(mv.expected_contents(payload), want)
    h = read_header(payload)
    assert h.n_outdoor == len(want["point_index"]) == decode_tile(payload).el_deg.shape[0]


@pytest.mark.parametrize("vector", MANIFEST["corrupt"], ids=lambda c: c["name"])
def test_python_decoder_rejects_corrupt_vector(vector: dict[str, Any]) -> None:
    payload = (VECTORS / vector["payload"]).read_bytes()
    with pytest.raises(TileFormatError) as info:
        decode_tile(payload)
    assert type(info.value) is ERRORS[vector["error"]], f"{vector['about']}: {info.type.__name__}: {info.value}"


def test_vectors_are_small() -> None:
    sizes = {p.name: p.stat().st_size for p in VECTORS.iterdir()}
    # the largest: ring_v2.json and ring_v3.json (257 edges, to reach the 2-byte ids of formats 2 and 3)
    assert max(sizes.values()) < 20_000, sizes
    assert sum(sizes.values()) < 96_000


def test_javascript_decoder_reads_the_vectors() -> None:
    """The JS decoder's own suite (js/tileformat/test/) over the same folder, with node's test runner."""
    exe = node()
    need("node", exe is not None, "node is not installed (the JS decoder's tests need Node.js ≥ 18)")
    need("node", js_installed(), f"the JS packages are not installed: run `npm ci --prefix {JS_DIR}`")
    assert exe is not None
    r = subprocess.run([exe, "--test", "test/"], cwd=JS_DIR / "tileformat", capture_output=True, text=True,
                       timeout=300, env={"PATH": str(Path(exe).parent), "SHADOWMATCH_VECTORS": str(VECTORS)})
    tail = "\n".join(r.stdout.splitlines()[-12:])
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    n_bomb_tests = 5  # js/tileformat/test/bombs.test.js: four bombs refused, the golden tile still decoded
    n_tests = len(MANIFEST['golden']) + len(MANIFEST['corrupt']) + 2 + n_bomb_tests
    assert "# fail 0" in r.stdout and f"# pass {n_tests}" in r.stdout, tail
