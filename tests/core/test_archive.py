"""PMTiles archives: round trip, metadata, atomic writes, corrupt files."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest
from pmtiles.tile import zxy_to_tileid

from shadowmatch.core.archive import ArchiveReader, ArchiveWriter, etag_of
from shadowmatch.core.errors import ArchiveError
from shadowmatch.core.tileformat import decode_tile, encode_tile
from shadowmatch.core.tiles import TileId, TileScheme

from .tilesamples import canyon_tile, sample_metadata, write_sample_archive


def test_round_trip(tmp_path):
    path = tmp_path / "a.pmtiles"
    tiles = write_sample_archive(path)
    with ArchiveReader(path) as r:
        assert len(r) == 3
        assert set(r.tile_ids()) == set(tiles)
        assert r.tile_ids() == sorted(tiles, key=lambda t: zxy_to_tileid(*t))  # Hilbert order
        assert r.metadata["name"] == "test" and r.scheme == TileScheme(19, 8)
        for t in tiles:
            p = r.get_payload(t)
            assert p is not None and decode_tile(p).tile == t
        assert r.get_payload(TileId(19, 1, 1)) is None
        assert r.get_decoded(TileId(19, 1, 1)) is None
        d1 = r.get_decoded(tiles[0])
        d2 = r.get_decoded(tiles[0])
        assert d1 is d2 and r.cache_hits == 1
        assert TileId(19, 428425, 228811) in r and (5, 99, 99) not in r and "x" not in r
    assert path.read_bytes()[:7] == b"PMTiles"


def test_bounded_lru(tmp_path):
    path = tmp_path / "a.pmtiles"
    tiles = write_sample_archive(path, n_tiles=4)
    with ArchiveReader(path, cache_tiles=2) as r:
        for t in tiles:
            r.get_decoded(t)
        assert len(r._cache) == 2 and r.cache_misses == 4


def test_metadata_required(tmp_path):
    with pytest.raises(ArchiveError, match="build_id"):
        ArchiveWriter(tmp_path / "x.pmtiles", {k: v for k, v in sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)).items()
                                               if k != "build_id"})


def test_writer_checks_payloads(tmp_path):
    w = ArchiveWriter(tmp_path / "x.pmtiles", sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)))
    with pytest.raises(ArchiveError, match="refusing"):
        w.add_tile(TileId(19, 428425, 228811), b"garbage")
    p = encode_tile(canyon_tile())
    with pytest.raises(ArchiveError, match="not 19"):
        w.add_tile(TileId(19, 1, 1), p)
    w.add_tile(TileId(19, 428425, 228811), p)
    with pytest.raises(ArchiveError, match="twice"):
        w.add_tile(TileId(19, 428425, 228811), p)
    w.abort()
    assert not (tmp_path / "x.pmtiles").exists()


def test_failed_write_leaves_old_file_and_no_temp(tmp_path):
    path = tmp_path / "a.pmtiles"
    write_sample_archive(path)
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        with ArchiveWriter(path, sample_metadata(TileScheme(19, 8), (0, 0, 1, 1))) as w:
            w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
            raise RuntimeError("interrupted")
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["a.pmtiles"]


def test_killed_writer_never_leaves_a_valid_looking_file(tmp_path):
    """SIGKILL in the middle of close(): the target does not exist, only a temp file may remain."""
    path = tmp_path / "k.pmtiles"
    code = textwrap.dedent(f"""
        import os, sys
        sys.path.insert(0, {str(os.path.dirname(os.path.dirname(__file__)))!r})
        from core.tilesamples import canyon_tile, sample_metadata
        from shadowmatch.core.archive import ArchiveWriter
        from shadowmatch.core.tileformat import encode_tile
        from shadowmatch.core.tiles import TileId, TileScheme
        import pmtiles.writer as pw
        orig = pw.Writer.finalize
        def killed(self, *a, **k):
            self.f.write(b"PMTiles\\x03partial")
            self.f.flush()
            os.kill(os.getpid(), 9)
        pw.Writer.finalize = killed
        w = ArchiveWriter({str(path)!r}, sample_metadata(TileScheme(19, 8), (0, 0, 1, 1)))
        w.add_tile(TileId(19, 428425, 228811), encode_tile(canyon_tile()))
        w.close()
    """)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert proc.returncode == -9, proc.stderr.decode()
    assert not path.exists()


@pytest.mark.parametrize("content", [b"", b"not an archive at all" * 10, b"PMTiles\x03" + bytes(200)])
def test_reader_rejects_garbage(tmp_path, content):
    p = tmp_path / "g.pmtiles"
    p.write_bytes(content)
    with pytest.raises(ArchiveError):
        ArchiveReader(p)


def test_reader_missing_file(tmp_path):
    with pytest.raises(ArchiveError, match="cannot open"):
        ArchiveReader(tmp_path / "nope.pmtiles")


def test_etag_is_strong_and_content_addressed():
    a = etag_of(b"abc")
    assert a.startswith('"') and a.endswith('"') and not a.startswith('W/')
    assert a == etag_of(b"abc") != etag_of(b"abd")
